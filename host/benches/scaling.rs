//! How a frame's time and memory grow with the edge pixel count `N` and the map size, so that a
//! user can size an ECU: `cargo bench -p eepnet-host --bench scaling [-- --out FILE.json]`.
//!
//! One real KITTI frame (`../shared/data/kitti`, 000000), the shipped model
//! (`models/eepnet-micro-sep-h32-corridor2.onnx`, one thread) and the fastest score kernel this CPU has
//! (`eepnet_kernels::best`), through the default pipeline (`Config::KITTI_GEOMETRY` with the
//! view head's window, as `eepnet register` runs it). For each map width (64 x 1024, 2048, 4096;
//! the window keeps its 90 degrees) and each `N_r = N_c = N` (1000 to 6000 asked; what the edge
//! stage found is reported), and at 64 x 1024, N = 3000 for each corridor radius (4 to 32 crop
//! px, one guided matching alone; and 0: dense matching alone), every stage runs `REPEATS` times
//! and its median is kept: front end, CNN, window, azimuth, prior, matching (guided, once per
//! azimuth hypothesis when the azimuth is unsure), correspondences, pose (RANSAC at most 500 draws, on the model's mostly wrong
//! correspondences) and select. Workspace bytes are `Config::workspace_lengths().bytes()`, the
//! core's whole per-frame memory (the CNN's own is the runtime's). Prints a Markdown table;
//! `--out` also writes the rows as JSON (`tools/plot_scaling.py` draws them).

use eepnet_core::pipeline::{CameraFrame, Config, Frame, RegisterError, Registrar, Stage, Sweep};
use eepnet_host::run::network::{CnnFeatures, Network};
use eepnet_host::run::timing::StageClock;
use eepnet_host::run::workspace::HostWorkspace;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/kitti");
const MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/eepnet-micro-sep-h32-corridor2.onnx"
);
const REPEATS: usize = 5;
const MAPS: [(usize, usize); 3] = [(64, 1024), (64, 2048), (64, 4096)];
const EDGES: [usize; 5] = [1000, 2000, 3000, 4000, 6000];
/// Corridor radii (crop px) run at 64 x 1024, N = 3000; 0 is dense matching.
const CORRIDORS: [f32; 7] = [0.0, 4.0, 8.0, 12.0, 16.0, 24.0, 32.0];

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
    corridor_px: f32,
    /// A row of the corridor sweep (dense matching only at radius 0, never beside).
    sweep: bool,
    edges: (usize, usize),
    matches: usize,
    workspace_bytes: usize,
    ms: [f64; STAGES.len()],
}

/// Column names: the core's stage names, the CNN's as the reports call it.
const STAGES: [&str; Stage::COUNT] = {
    let mut names = [""; Stage::COUNT];
    let mut i = 0;
    while i < Stage::COUNT {
        names[i] = match Stage::ALL[i] {
            Stage::Features => "CNN",
            s => s.name(),
        };
        i += 1;
    }
    names
};

fn run(
    (map, asked, corridor_px, in_sweep): ((usize, usize), usize, f32, bool),
    net: &Network,
    pts: &[[f32; 4]],
    img: &image::RgbImage,
) -> Row {
    let mut cfg = Config::KITTI_GEOMETRY;
    cfg.projection.height = map.0;
    cfg.projection.width = map.1;
    cfg.reflectance_edges.max_pixels = asked;
    cfg.camera_edges.max_pixels = asked;
    // The same 90 degrees at every width.
    cfg.window.width = cfg.window.width * map.1 / 1024;
    cfg.window.max_edges = cfg.window.max_edges.min(asked);
    cfg.prior.corridor_px = corridor_px;
    // The corridor sweep times one guided matching alone (radius 0: dense alone), not the
    // runs of the azimuth's runners-up the default adds when it is unsure.
    if in_sweep {
        cfg.prior.dense_when_weak = false;
        cfg.prior.hypotheses = 1;
    }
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
    let mut network = CnnFeatures::new(net).with_view_head();
    let mut times: [Vec<f64>; STAGES.len()] = Default::default();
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
        for (k, stage) in Stage::ALL.into_iter().enumerate() {
            times[k].push(*ms.stage(stage));
        }
    }
    Row {
        map,
        asked,
        corridor_px,
        sweep: in_sweep,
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
    let corridor = Config::KITTI_GEOMETRY.prior.corridor_px;
    for map in MAPS {
        let net = Network::load(std::path::Path::new(MODEL), map.0, map.1).expect("model");
        for asked in EDGES {
            rows.push(run((map, asked, corridor, false), &net, &pts, &img));
        }
        if map == MAPS[0] {
            for c in CORRIDORS {
                rows.push(run((map, 3000, c, true), &net, &pts, &img));
            }
        }
    }
    print!("| map | N asked | corridor px | N_r, N_c found | matches | workspace |");
    for s in STAGES {
        print!(" {s} ms |");
    }
    println!(" total ms |");
    println!(
        "|---|---|---|---|---|---|{}---|",
        "---|".repeat(STAGES.len())
    );
    for r in &rows {
        print!(
            "| {} x {} | {} | {} | {}, {} | {} | {:.2} MB |",
            r.map.0,
            r.map.1,
            r.asked,
            r.corridor_px,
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
                    "corridor_px": r.corridor_px,
                    "corridor_sweep": r.sweep,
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
