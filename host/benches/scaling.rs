//! How a frame's time and memory grow with the edge pixel count `N` and the map size, so that a
//! user can size an ECU: `cargo bench -p eepnet-host --bench scaling [-- --out FILE.json]`.
//!
//! One real KITTI frame (`../shared/data/kitti`, 000000), the shipped model
//! (`models/eepnet-micro.onnx`, one thread) and the fastest score kernel this CPU has
//! (`eepnet_kernels::best`). For each map size (32 x 512, 64 x 1024, 128 x 2048) and each
//! `N_r = N_c = N` (500 to 6000 asked; what the edge stage found is reported), every stage runs
//! `REPEATS` times and its median is kept: front end, CNN, matching (sampling and the matching
//! layer), correspondences, pose (EPnP + LO-RANSAC + LM on the model's correspondences, which on
//! an unseen frame are mostly wrong: RANSAC near its cap, the pose stage's worst case). Workspace
//! bytes are `Config::workspace_lengths().bytes()`, the core's whole per-frame memory (the CNN's
//! own is the runtime's). Prints a Markdown table; `--out` also writes the rows as JSON
//! (`tools/plot_scaling.py` draws them).

use eepnet_core::pipeline::{CameraFrame, Config, Frame, RegisterError, Registrar, Stage, Sweep};
use eepnet_host::run::network::{CnnFeatures, Network};
use eepnet_host::run::timing::StageClock;
use eepnet_host::run::workspace::HostWorkspace;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/kitti");
const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/eepnet-micro.onnx");
const REPEATS: usize = 5;
const MAPS: [(usize, usize); 3] = [(32, 512), (64, 1024), (128, 2048)];
const EDGES: [usize; 6] = [500, 1000, 2000, 3000, 4000, 6000];

fn sweep() -> Vec<[f32; 4]> {
    let bytes = std::fs::read(format!("{DATA}/velodyne/000000.bin")).expect("velodyne file");
    bytes
        .chunks_exact(16)
        .map(|c| {
            core::array::from_fn(|k| {
                f32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]])
            })
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// KITTI intrinsics of camera 2 (`calib/000000.txt`, P2), full resolution.
fn intrinsics() -> eepnet_core::Intrinsics {
    let text = std::fs::read_to_string(format!("{DATA}/calib/000000.txt")).expect("calib file");
    let p2: Vec<f64> = text
        .lines()
        .find_map(|l| l.strip_prefix("P2:"))
        .expect("P2 line")
        .split_whitespace()
        .map(|v| v.parse().expect("number"))
        .collect();
    eepnet_core::Intrinsics::new(p2[0], p2[5], p2[2], p2[6])
}

struct Row {
    map: (usize, usize),
    asked: usize,
    edges: (usize, usize),
    matches: usize,
    workspace_bytes: usize,
    ms: [f64; 5],
}

const STAGES: [&str; 5] = ["front end", "CNN", "matching", "correspondences", "pose"];

fn run(
    map: (usize, usize),
    asked: usize,
    net: &Network,
    pts: &[[f32; 4]],
    img: &image::RgbImage,
) -> Row {
    let mut cfg = Config::KITTI;
    cfg.projection.height = map.0;
    cfg.projection.width = map.1;
    cfg.reflectance_edges.max_pixels = asked;
    cfg.camera_edges.max_pixels = asked;
    cfg.window.max_edges = cfg.window.max_edges.min(asked);
    let registrar = Registrar::new(cfg).expect("config");
    let mut host = HostWorkspace::new(&cfg);
    let camera = CameraFrame {
        rgb: img.as_raw(),
        width: img.width() as usize,
        height: img.height() as usize,
        intrinsics: intrinsics(),
    };
    let sweep = Sweep {
        points: pts,
        rings: None,
    };
    let registrar = registrar.with_kernel(eepnet_kernels::best());
    let frame = Frame::recorded(sweep, camera);
    let mut network = CnnFeatures::new(net);
    let mut times: [Vec<f64>; 5] = Default::default();
    let (mut edges, mut matches) = ((0, 0), 0);
    for _ in 0..REPEATS {
        let mut ws = host.view().expect("workspace");
        let mut clock = StageClock::default();
        // A failed pose is an outcome here (most of an unseen frame's matches are wrong); any
        // other error is a broken benchmark.
        match registrar.register_with(&mut ws, &frame, &mut network, &mut clock) {
            Ok(_) | Err(RegisterError::Pose(_)) => {}
            Err(e) => panic!("{} x {}, N {asked}: {e}", map.0, map.1),
        }
        let front = ws.front_end().expect("front end ran");
        edges = (front.edges_r.selected, front.edges_c.selected);
        matches = ws.matches().len();
        let ms = &clock.ms;
        for (k, v) in [
            *ms.stage(Stage::FrontEnd),
            *ms.stage(Stage::Features),
            *ms.stage(Stage::Matching),
            *ms.stage(Stage::Correspondences),
            *ms.stage(Stage::Pose),
        ]
        .into_iter()
        .enumerate()
        {
            times[k].push(v);
        }
    }
    Row {
        map,
        asked,
        edges,
        matches,
        workspace_bytes: cfg.workspace_lengths().bytes(),
        ms: times.map(median),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .iter()
        .position(|a| a == "--out")
        .and_then(|i| args.get(i + 1));
    if args.iter().any(|a| a == "--list") {
        return; // `cargo bench -- --list` asks what is here
    }
    let pts = sweep();
    let img = image::open(format!("{DATA}/image_2/000000.png"))
        .expect("png")
        .to_rgb8();
    println!(
        "scaling on one core: KITTI 000000, {}, score kernel {}, median of {REPEATS}",
        MODEL.rsplit('/').next().unwrap_or(MODEL),
        eepnet_kernels::best().name()
    );
    let mut rows = Vec::new();
    for map in MAPS {
        let net = Network::load(std::path::Path::new(MODEL), map.0, map.1).expect("model");
        for asked in EDGES {
            rows.push(run(map, asked, &net, &pts, &img));
        }
    }
    print!("| map | N asked | N_r, N_c found | matches | workspace |");
    for s in STAGES {
        print!(" {s} ms |");
    }
    println!(" total ms |");
    println!("|---|---|---|---|---|{}---|", "---|".repeat(STAGES.len()));
    for r in &rows {
        print!(
            "| {} x {} | {} | {}, {} | {} | {:.2} MB |",
            r.map.0,
            r.map.1,
            r.asked,
            r.edges.0,
            r.edges.1,
            r.matches,
            r.workspace_bytes as f64 / 1e6
        );
        for v in r.ms {
            print!(" {v:.1} |");
        }
        println!(" {:.1} |", r.ms.iter().sum::<f64>());
    }
    if let Some(path) = out {
        let json: Vec<serde_json::Value> = rows
            .iter()
            .map(|r| {
                let ms: serde_json::Map<String, serde_json::Value> = STAGES
                    .iter()
                    .zip(r.ms)
                    .map(|(s, v)| (s.to_string(), v.into()))
                    .collect();
                serde_json::json!({
                    "map": [r.map.0, r.map.1],
                    "asked": r.asked,
                    "edges": [r.edges.0, r.edges.1],
                    "matches": r.matches,
                    "workspace_bytes": r.workspace_bytes,
                    "ms": ms,
                })
            })
            .collect();
        let text = serde_json::to_string_pretty(&json).expect("rows as JSON");
        std::fs::write(path, text + "\n").expect("writing --out");
        println!("wrote {path}");
    }
}
