//! The image's frame loop on simulated pins, fed a real recorded KITTI frame and the worst-case
//! scenarios built from it; and the allocation counter that proves "no heap".

use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

use eepnet_core::pipeline::NoProbe;
use eepnet_core::pipeline::{RegisterError, Registrar, Stage};
use eepnet_core::PoseError;
use eepnet_firmware_sim::frame::{slot, STAGES};
use eepnet_firmware_sim::hal::{FrameLoop, LoopError, SimDelay, SimTrigger};
use eepnet_firmware_sim::harness::alloc::{thread_calls, total_calls, CountingAlloc};
use eepnet_firmware_sim::harness::measure::{measure_frame, RecordedSource};
use eepnet_firmware_sim::harness::scenarios::{prepare, Scenario};
use eepnet_firmware_sim::{InputStorage, Storage, CONFIG};

/// Stages a frame of the image runs: every core stage but the rig prior's three (azimuth,
/// prior, select), since the image runs `Config::KITTI`, whose prior is off.
const RUN_STAGES: usize = STAGES.len() - 3;
const _: () = assert!(!eepnet_firmware_sim::CONFIG.prior.enabled);

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

static WORKSPACE: Mutex<Storage> = Mutex::new(Storage::new());
static INPUTS: Mutex<InputStorage> = Mutex::new(InputStorage::new());
/// The statics are shared: one test at a time prepares and runs a frame.
static SERIAL: Mutex<()> = Mutex::new(());

fn recording() -> &'static [u8] {
    static REC: OnceLock<Vec<u8>> = OnceLock::new();
    REC.get_or_init(|| {
        let data = PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../shared/data/kitti"
        ));
        let r = eepnet_host::run::record::record_frame(&data, "000000", Some(7))
            .expect("recording KITTI frame 000000 (is ../shared/data/kitti there?)");
        assert!(r.host_ok, "the host registers this frame");
        r.bytes
    })
}

fn prepared(s: Scenario) -> eepnet_firmware_sim::harness::recording::RecordMeta {
    let mut inputs = INPUTS.lock().unwrap();
    let mut ws = WORKSPACE.lock().unwrap();
    prepare(s, recording(), &mut inputs, &mut ws).unwrap()
}

#[test]
fn the_loop_on_simulated_pins_registers_a_recorded_frame_without_heap() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let meta = prepared(Scenario::Recorded);
    let run = measure_frame(&WORKSPACE, &INPUTS, meta).unwrap();
    let r = run.outcome.result.expect("the frame registers");
    // Bit for bit what the host computed for the same frame.
    assert_eq!(r.pose.to_row_major_4x4()[..12], meta.host_pose[..]);
    assert_eq!(r.ransac.map_or(0, |x| x.inliers), meta.host_inliers);
    assert_eq!(run.outcome.matches, meta.host_matches);
    let e = eepnet_core::protocol::metrics::RegistrationError::between(&meta.gt, &r.pose);
    assert!(e.rre_deg < 5.0 && e.rte_m < 2.0, "{e:?}");
    assert_eq!(run.heap_allocations, 0);
    assert_eq!(run.stage_allocations, [0; STAGES.len()]);
    // No window in a recording: the window stage does not run.
    assert_eq!(run.outcome.stages_run, RUN_STAGES - 1);
    assert_eq!(run.stage_stack_bytes[slot(Stage::Window)], 0);
    // The loop waited for two rising edges (one per run), sleeping between polls.
    assert!(run.trigger_reads >= 2 * 90, "{}", run.trigger_reads);
    assert!(run.slept_ns > 0);
    assert!(run.peak_stack_bytes > 1000 && run.peak_stack_bytes < 1 << 20);
}

#[test]
fn every_scenario_returns_a_result_or_a_typed_error() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for s in Scenario::ALL {
        let meta = prepared(s);
        let run = measure_frame(&WORKSPACE, &INPUTS, meta).unwrap();
        let o = run.outcome;
        assert_eq!(run.heap_allocations, 0, "{s:?}");
        match s {
            Scenario::Recorded => assert!(o.result.is_ok()),
            // Checked in detail on its own below, against `worst`.
            Scenario::WorstWindow => {
                assert_eq!(o.stages_run, RUN_STAGES);
                assert!(
                    matches!(o.result, Err(RegisterError::Pose(PoseError::NoConsensus))),
                    "{:?}",
                    o.result
                );
            }
            Scenario::Worst => {
                // Both edge sets full, (nearly) every edge matched, RANSAC without consensus.
                let (nr, nc) = (CONFIG.max_reflectance_edges(), CONFIG.max_camera_edges());
                assert_eq!(o.edges, (nr, nc));
                assert!(o.matches * 10 >= 9 * nr.min(nc), "{} matches", o.matches);
                assert_eq!(o.correspondences, o.matches);
                assert_eq!(o.stages_run, RUN_STAGES - 1, "no window stage");
                assert!(
                    matches!(o.result, Err(RegisterError::Pose(PoseError::NoConsensus))),
                    "{:?}",
                    o.result
                );
            }
            Scenario::Empty | Scenario::Nan => {
                assert!(
                    matches!(o.result, Err(RegisterError::Frontend(_))),
                    "{:?}",
                    o.result
                );
            }
        }
    }
}

#[test]
fn the_worst_window_scenario_runs_all_five_stages_on_the_windows_edge_pixels() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let worst = measure_frame(&WORKSPACE, &INPUTS, prepared(Scenario::Worst)).unwrap();
    let meta = prepared(Scenario::WorstWindow);
    let w = meta.window.expect("worst-window hands the frame a window");
    assert_eq!(w.width, CONFIG.window.width);
    assert_eq!(w.map_width, CONFIG.projection.width);
    let run = measure_frame(&WORKSPACE, &INPUTS, meta).unwrap();
    let o = run.outcome;
    assert_eq!(run.heap_allocations, 0);
    assert_eq!(run.stage_allocations, [0; STAGES.len()]);
    assert_eq!(o.stages_run, RUN_STAGES);
    // Every stage that runs uses stack; the prior's stages (off in the image) none.
    let prior = [Stage::Azimuth, Stage::Prior, Stage::Select];
    for (i, st) in STAGES.iter().enumerate() {
        let used = run.stage_stack_bytes[i] > 0;
        assert_eq!(used, !prior.contains(st), "{st:?}: {run:?}");
    }
    // The window's edge pixels: fewer than the whole map's, at most its budget; every one
    // matched (one exact partner each), and still no pose explains them.
    let (nr, nc) = o.edges;
    assert!(
        nr > 0 && nr < worst.outcome.edges.0,
        "{nr} vs {:?}",
        worst.outcome.edges
    );
    assert!(nr <= CONFIG.window.max_edges, "{nr}");
    assert_eq!(nc, CONFIG.max_camera_edges());
    assert!(o.matches * 10 >= 9 * nr, "{} matches of {nr}", o.matches);
    assert_eq!(o.correspondences, o.matches);
    assert!(
        matches!(o.result, Err(RegisterError::Pose(PoseError::NoConsensus))),
        "{:?}",
        o.result
    );
}

#[test]
fn a_trigger_that_never_rises_is_a_typed_timeout() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let meta = prepared(Scenario::Empty);
    let inputs = INPUTS.lock().unwrap();
    let mut storage = WORKSPACE.lock().unwrap();
    let mut ws = storage.workspace(&CONFIG).unwrap();
    let registrar = Registrar::new(CONFIG).unwrap();
    let mut source = RecordedSource {
        inputs: &inputs,
        meta,
    };
    let mut lp = FrameLoop::new(SimTrigger::stuck_low(), SimDelay::new(), 50, 20);
    let r = lp.step(&registrar, &mut ws, &mut source, &mut NoProbe);
    assert!(matches!(r, Err(LoopError::TriggerTimeout { polls: 20 })));
    let (pin, delay) = lp.into_parts();
    assert_eq!(pin.reads(), 20);
    assert_eq!(delay.elapsed_ns(), 20 * 50_000);
}

#[test]
fn the_allocation_counter_counts_a_deliberate_allocation() {
    let (t0, g0) = (thread_calls(), total_calls());
    let v: Vec<u64> = std::hint::black_box(vec![1, 2, 3]);
    let t1 = thread_calls();
    drop(v);
    let t2 = thread_calls();
    assert_eq!(t1 - t0, 1, "one alloc");
    assert_eq!(t2 - t1, 1, "one dealloc");
    assert!(total_calls() - g0 >= 2);
    // Another thread's allocations are not this thread's.
    let t3 = thread_calls();
    std::thread::spawn(|| drop(std::hint::black_box(Box::new(7u8))))
        .join()
        .unwrap();
    assert!(
        thread_calls() - t3 < 10,
        "spawning allocates a little, the child's box is not ours"
    );
}
