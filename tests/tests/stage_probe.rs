//! The core owns the stage sequence: a [`StageProbe`] sees every stage it runs entered and left
//! in order, `on_correspondences` once between the correspondences and the pose, nothing after
//! a stage that failed; and what `on_correspondences` leaves is what the pose stage gets.

use std::path::PathBuf;

use eepnet_core::frontend::centred_on;
use eepnet_core::pipeline::{
    CameraFrame, Config, Frame, RegisterError, Registrar, Registration, Stage, StageProbe, Sweep,
};
use eepnet_core::Correspondence;
use eepnet_host::run::oracle::OracleNetwork;
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::kitti::{load_frame, KittiFrame};

fn frame() -> KittiFrame {
    let dir = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/kitti"
    ));
    load_frame(&dir, "000000").unwrap()
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Event {
    Enter(Stage),
    Exit(Stage),
    Correspondences(usize),
}

/// Records the events; with `scramble`, moves every correspondence's pixel far off.
#[derive(Default)]
struct Recorder {
    events: Vec<Event>,
    scramble: bool,
}

impl StageProbe for Recorder {
    fn enter(&mut self, stage: Stage) {
        self.events.push(Event::Enter(stage));
    }
    fn exit(&mut self, stage: Stage) {
        self.events.push(Event::Exit(stage));
    }
    fn on_correspondences(&mut self, c: &mut [Correspondence]) {
        self.events.push(Event::Correspondences(c.len()));
        if self.scramble {
            for (i, x) in c.iter_mut().enumerate() {
                x.pixel = [(i * 37 % 1200) as f64, (i * 91 % 370) as f64];
            }
        }
    }
}

/// The whole frame 000000 with oracle features, through the core's one entry, with a known
/// window (the forward half of the map) when `window`.
fn run(
    f: &KittiFrame,
    rgb: &[u8],
    window: bool,
    probe: &mut Recorder,
) -> Result<Registration, RegisterError> {
    let cfg = Config::KITTI;
    let mut host = HostWorkspace::new(&cfg);
    let mut ws = host.view()?;
    let reg = Registrar::new(cfg)?;
    let k = f.calib.intrinsics(2).unwrap();
    let gt = f.calib.velo_to_cam(2).unwrap();
    let camera = CameraFrame {
        rgb,
        width: f.image.width,
        height: f.image.height,
        intrinsics: k,
    };
    let sweep = Sweep {
        points: &f.points,
        rings: None,
    };
    let w = cfg.projection.width;
    let mut oracle = OracleNetwork::new(&f.points, gt, k);
    // The forward-looking half of the map (the camera looks along +x: the middle column).
    let known = centred_on(w as f32 / 2.0, cfg.window.width, w).unwrap();
    if window {
        oracle.window = Some(known);
    }
    let r = reg.register_with(&mut ws, &Frame::recorded(sweep, camera), &mut oracle, probe);
    if window && r.is_ok() {
        let out = ws.window().copied().expect("the window stage ran");
        assert!(out.used && out.confidence == 1.0);
        assert_eq!(r.as_ref().ok().and_then(|r| r.window), Some(out));
        assert_eq!(
            out.edges.map(|e| e.selected),
            Some(ws.reflectance_edges().len())
        );
        assert!(ws
            .reflectance_edges()
            .iter()
            .all(|e| known.contains(usize::from(e.u))));
    }
    r
}

fn bracket(stages: &[Stage]) -> Vec<Event> {
    stages
        .iter()
        .flat_map(|&s| [Event::Enter(s), Event::Exit(s)])
        .collect()
}

#[test]
fn every_stage_is_bracketed_in_order_and_the_hook_runs_before_the_pose() {
    let f = frame();
    for window in [false, true] {
        let mut p = Recorder::default();
        let r = run(&f, &f.image.data, window, &mut p).unwrap();
        let mut want = bracket(if window {
            &[
                Stage::FrontEnd,
                Stage::Features,
                Stage::Window,
                Stage::Matching,
                Stage::Correspondences,
            ]
        } else {
            &[
                Stage::FrontEnd,
                Stage::Features,
                Stage::Matching,
                Stage::Correspondences,
            ]
        });
        want.push(Event::Correspondences(r.correspondences));
        want.extend(bracket(&[Stage::Pose]));
        assert_eq!(p.events, want, "window {window}");
    }
}

#[test]
fn a_failing_stage_is_left_and_nothing_after_it_runs() {
    let f = frame();
    let black = vec![0u8; f.image.data.len()];
    let mut p = Recorder::default();
    assert_eq!(
        run(&f, &black, false, &mut p),
        Err(RegisterError::NoCameraEdges)
    );
    assert_eq!(
        p.events,
        bracket(&[Stage::FrontEnd, Stage::Features, Stage::Matching])
    );
}

#[test]
fn the_pose_stage_gets_what_the_hook_left() {
    let f = frame();
    let clean = run(&f, &f.image.data, false, &mut Recorder::default()).unwrap();
    let mut p = Recorder {
        scramble: true,
        ..Recorder::default()
    };
    let scrambled = run(&f, &f.image.data, false, &mut p);
    assert_ne!(scrambled.map(|r| r.pose), Ok(clean.pose));
}
