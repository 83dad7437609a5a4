//! The image's frame loop on simulated pins, fed a real recorded KITTI frame and the worst-case
//! scenarios built from it; and the allocation counter that proves "no heap".

use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

use eepnet_core::frontend::CameraCrop;
use eepnet_core::matching::MAX_CANDIDATES;
use eepnet_core::pipeline::NoProbe;
use eepnet_core::pipeline::{PoseSource, PriorOutcome, RegisterError, Registrar, Stage};
use eepnet_firmware_sim::frame::{process_frame, slot, FrameOutcome, STAGES};
use eepnet_firmware_sim::hal::{FrameLoop, LoopError, SimDelay, SimTrigger};
use eepnet_firmware_sim::harness::alloc::{thread_calls, total_calls, CountingAlloc};
use eepnet_firmware_sim::harness::measure::{measure_frame, RecordedSource};
use eepnet_firmware_sim::harness::scenarios::{prepare, Scenario};
use eepnet_firmware_sim::{InputStorage, Storage, CONFIG};

/// Stages a frame of the image runs when its azimuth search finds a prior and its inputs carry
/// no window: every core stage (the image runs the geometry-first pipeline, the rig prior on)
/// but the window.
const RUN_STAGES: usize = STAGES.len() - 1;
const _: () = assert!(eepnet_firmware_sim::CONFIG.prior.enabled);
// The model's defaults: a weak azimuth tests its runners-up in corridors, never dense matching.
const _: () = assert!(!eepnet_firmware_sim::CONFIG.prior.dense_when_weak);
const _: () = assert!(eepnet_firmware_sim::CONFIG.prior.hypotheses == 3);

/// Entries into each stage ([`STAGES`] order) of a frame with prior `p` (the window stage once
/// when `windowed`): every stage once with a clear winner. With none, the prior stage once more per alternative
/// tried, and the back end (matching, correspondences, pose) once per hypothesis tested, and
/// once more when the one that went on did not run last (the alternatives run first, then the
/// estimate, then dense matching when on).
fn entries_with_prior(p: &PriorOutcome, windowed: bool) -> [u8; STAGES.len()] {
    let h = &p.hypotheses;
    let tested = h.tested.iter().flatten().count() + usize::from(h.dense.is_some());
    let (tried, back) = if tested == 0 {
        (0, 1)
    } else {
        let n = usize::from(CONFIG.prior.hypotheses) - 1;
        let tried = p.azimuth.alternatives.iter().take(n).flatten().count();
        (tried, tested)
    };
    let mut e = [1; STAGES.len()];
    e[slot(Stage::Window)] = u8::from(windowed);
    e[slot(Stage::Prior)] = 1 + tried as u8;
    for st in [Stage::Matching, Stage::Correspondences, Stage::Pose] {
        e[slot(st)] = back as u8;
    }
    e
}

/// Entries of a frame whose azimuth search found no prior: front end, features, the window
/// stage when `windowed`, the azimuth search; then `RegisterError::NoPrior` (no dense
/// matching in the image).
fn entries_without_prior(windowed: bool) -> [u8; STAGES.len()] {
    let mut e = [0; STAGES.len()];
    for st in [Stage::FrontEnd, Stage::Features, Stage::Azimuth] {
        e[slot(st)] = 1;
    }
    e[slot(Stage::Window)] = u8::from(windowed);
    e
}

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
        assert_eq!(
            eepnet_host::run::record::CONFIG,
            CONFIG,
            "the recorder records with the image's configuration"
        );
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
    // No window in a recording: the window stage does not run; the prior's stages do.
    assert_eq!(run.outcome.stages_run, STAGES.len());
    // The recording's true window: the window stage runs, then the prior's stages.
    assert!(meta.window.is_some());
    let p = r.prior.expect("the azimuth search found a prior");
    assert_eq!(run.outcome.entries, entries_with_prior(&p, true), "{p:?}");
    assert!(r.window.is_some_and(|w| w.used), "{r:?}");
    assert!(run.stage_stack_bytes[slot(Stage::Window)] > 0);
    // The loop waited for two rising edges (one per run), sleeping between polls.
    assert!(run.trigger_reads >= 2 * 90, "{}", run.trigger_reads);
    assert!(run.slept_ns > 0);
    assert!(run.peak_stack_bytes > 1000 && run.peak_stack_bytes < 1 << 20);
}

/// Runs scenario `s` on the test's own workspace and counts, of the LiDAR edge pixels the
/// frame left there, how many have fewer than [`MAX_CANDIDATES`] camera edge pixels within
/// the round-0 corridor radius of where the frame's prior pose puts the point behind them
/// (computed here, from the workspace and the inputs alone): (outcome, short, edge pixels).
fn run_and_count_short_corridors(s: Scenario) -> (FrameOutcome, usize, usize) {
    let meta = prepared(s);
    let inputs = INPUTS.lock().unwrap();
    let mut storage = WORKSPACE.lock().unwrap();
    let mut ws = storage.workspace(&CONFIG).unwrap();
    let registrar = Registrar::new(CONFIG).unwrap();
    let o = process_frame(&registrar, &mut ws, &meta.inputs(&inputs), &mut NoProbe);
    // The workspace ends with the matches and inlier mask of the run that went on (with a weak
    // azimuth, the leader's kept aside while the others ran).
    if let Ok(r) = &o.result {
        assert_eq!(ws.matches().len(), r.matches, "{s:?}");
        let inliers = ws.inliers().iter().filter(|&&b| b).count();
        assert_eq!(Some(inliers), r.ransac.map(|x| x.inliers), "{s:?}");
    }
    let prior = ws.prior().expect("the frame has a prior");
    let m = prior.pose.to_row_major_4x4();
    let crop = CameraCrop::centred(
        meta.width,
        meta.height,
        CONFIG.crop.width,
        CONFIG.crop.height,
    )
    .unwrap();
    let k = crop.intrinsics(&meta.intrinsics);
    let r = f64::from(CONFIG.prior.corridor_radius(0));
    let (er, ec, index) = (ws.reflectance_edges(), ws.camera_edges(), ws.index_map());
    let w = CONFIG.projection.width;
    let short = er
        .iter()
        .filter(|e| {
            let p = inputs.posed[index[usize::from(e.v) * w + usize::from(e.u)] as usize];
            let x = [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
            let c: [f64; 3] = std::array::from_fn(|i| {
                m[4 * i] * x[0] + m[4 * i + 1] * x[1] + m[4 * i + 2] * x[2] + m[4 * i + 3]
            });
            if c[2] <= 1.5 {
                return true;
            }
            let (u, v) = (k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy);
            let n = ec
                .iter()
                .filter(|q| (f64::from(q.u) - u).powi(2) + (f64::from(q.v) - v).powi(2) <= r * r)
                .count();
            n < MAX_CANDIDATES
        })
        .count();
    (o, short, er.len())
}

#[test]
fn every_scenario_returns_a_result_or_a_typed_error() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (nr, nc) = (CONFIG.max_reflectance_edges(), CONFIG.max_camera_edges());
    for s in Scenario::ALL {
        let meta = prepared(s);
        let run = measure_frame(&WORKSPACE, &INPUTS, meta).unwrap();
        let o = run.outcome;
        assert_eq!(run.heap_allocations, 0, "{s:?}");
        assert_eq!(run.stage_allocations, [0; STAGES.len()], "{s:?}");
        match s {
            Scenario::Recorded => assert!(o.result.is_ok()),
            // Checked in detail on their own below.
            Scenario::Worst | Scenario::WorstCorridor | Scenario::NoPriorWindow => {}
            Scenario::WorstPrior => {
                // Every LiDAR edge pixel in view: the prior is solved on (nearly) all of them.
                assert_eq!(o.edges, (nr, nc));
                let r = o
                    .result
                    .expect("worst-prior keeps a pose (the prior's at least)");
                let p = r.prior.expect("worst-prior has a prior");
                assert!(p.pairs * 10 >= 9 * nr, "{} pairs of {nr}", p.pairs);
                assert_eq!(o.stages_run, RUN_STAGES, "{:?}", o.entries);
            }
            Scenario::NoPrior => {
                // No prior (every LiDAR edge point nearer than the search's 3 m), both edge
                // sets full: the frame ends after the azimuth search, nothing matched.
                assert_eq!(o.edges, (nr, nc));
                assert_eq!((o.matches, o.correspondences), (0, 0));
                assert_eq!(o.entries, entries_without_prior(false));
                assert_eq!(o.result.err(), Some(RegisterError::NoPrior));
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
fn the_corridor_scenarios_spend_the_pair_budget_and_the_sure_one_runs_ransac_to_its_cap() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (nr, nc) = (CONFIG.max_reflectance_edges(), CONFIG.max_camera_edges());
    let cap = CONFIG.ransac.max_iterations;
    for (s, weak) in [(Scenario::WorstCorridor, false), (Scenario::Worst, true)] {
        let (o, short, of) = run_and_count_short_corridors(s);
        assert_eq!(o.edges, (nr, nc), "{s:?}");
        let r = o.result.unwrap_or_else(|e| panic!("{s:?}: {e}"));
        let p = r.prior.expect("a prior");
        // Guided matching once; with a weak azimuth, once per hypothesis (all three tested).
        assert_eq!(o.entries, entries_with_prior(&p, false), "{s:?}: {p:?}");
        let tested = p.hypotheses.tested.iter().flatten().count();
        assert_eq!(tested, if weak { 3 } else { 0 }, "{s:?}: {p:?}");
        assert_eq!(
            (short, of),
            (0, nr),
            "{s:?}: corridors short of {MAX_CANDIDATES}"
        );
        assert_eq!(
            p.azimuth.confidence < CONFIG.prior.min_confidence,
            weak,
            "{s:?}: {p:?}"
        );
        // Every row in reach (all 3000) is over the row budget, so every k-th is matched; each
        // of those stopped at its share of the pair budget: the run scored (nearly) all of it.
        // The run kept is the estimate's (the whole budget) or a runner-up's (its own).
        let budget = match p.hypotheses.chosen {
            eepnet_core::pipeline::Chosen::Azimuth(0) => CONFIG.prior.corridor_pairs,
            _ => CONFIG
                .prior
                .alternative_pairs
                .min(CONFIG.prior.corridor_pairs),
        } as usize;
        let stride = nr.div_ceil(CONFIG.prior.corridor_rows as usize);
        let matched = nr.div_ceil(stride);
        assert!(stride > 1 && matched <= CONFIG.prior.corridor_rows as usize);
        let cs = r.corridors.unwrap_or_else(|| panic!("{s:?}: {r:?}"));
        assert_eq!((cs.rows, cs.capped), (matched, matched), "{s:?}: {cs:?}");
        assert!(cs.candidates <= budget, "{s:?}: {cs:?}");
        assert!(cs.candidates * 10 >= 9 * budget, "{s:?}: {cs:?}");
        // RANSAC ran on the matching it kept (the pose may still be the prior's); to its cap
        // with a sure azimuth (the weak one's capped corridors line the partners up along a
        // row, so its RANSAC finds a consensus early).
        let ransac = r.ransac.unwrap_or_else(|| panic!("{s:?}: {r:?}"));
        if !weak {
            assert_eq!(ransac.iterations, cap, "{s:?}: {ransac:?}");
        }
        assert!(o.matches * 3 >= matched, "{s:?}: {} matches", o.matches);
        assert!(matches!(r.source, PoseSource::Prior | PoseSource::Matching));
    }
}

#[test]
fn the_no_prior_window_scenario_runs_the_window_stage_then_ends_without_a_prior() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let worst = measure_frame(&WORKSPACE, &INPUTS, prepared(Scenario::NoPrior)).unwrap();
    let meta = prepared(Scenario::NoPriorWindow);
    let w = meta
        .window
        .expect("no-prior-window hands the frame a window");
    assert_eq!(w.width, CONFIG.window.width);
    assert_eq!(w.map_width, CONFIG.projection.width);
    let run = measure_frame(&WORKSPACE, &INPUTS, meta).unwrap();
    let o = run.outcome;
    assert_eq!(run.heap_allocations, 0);
    assert_eq!(run.stage_allocations, [0; STAGES.len()]);
    // The window stage, then no prior (every LiDAR edge point nearer than 3 m): the end.
    assert_eq!(o.entries, entries_without_prior(true));
    // Every stage that runs uses stack; the two it does not enter none.
    for (i, st) in STAGES.iter().enumerate() {
        let used = run.stage_stack_bytes[i] > 0;
        assert_eq!(used, o.entries[i] > 0, "{st:?}: {run:?}");
    }
    // The window's edge pixels: fewer than the whole map's, at most its budget; none matched.
    let (nr, nc) = o.edges;
    assert!(
        nr > 0 && nr < worst.outcome.edges.0,
        "{nr} vs {:?}",
        worst.outcome.edges
    );
    assert!(nr <= CONFIG.window.max_edges, "{nr}");
    assert_eq!(nc, CONFIG.max_camera_edges());
    assert_eq!((o.matches, o.correspondences), (0, 0));
    assert_eq!(o.result.err(), Some(RegisterError::NoPrior));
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
