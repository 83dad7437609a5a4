//! Text shown to people (poses as matrices, one registration's account) and the JSON fields
//! every registering command shares.

use eepnet_core::pipeline::{Config, PoseSource, Stage};
use eepnet_core::Pose;
use serde_json::{json, Map, Value};

use crate::run::register::{source_name, ChosenReport, FrameOutcome, PriorReport};
use eepnet_io::outln;

/// A pose as three indented rows `[R | t]` (rotation to 5 decimals, translation in metres to 4).
pub fn fmt_pose(p: &Pose) -> String {
    let m = p.to_row_major_4x4();
    (0..3)
        .map(|r| {
            format!(
                "  [{:9.5} {:9.5} {:9.5} | {:9.4}]",
                m[4 * r],
                m[4 * r + 1],
                m[4 * r + 2],
                m[4 * r + 3]
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// One registration, as `eepnet register` and `eepnet demo` print it: the perturbation, the
/// front end, the matches, the ground truth and the estimate with its errors and the paper's
/// accuracy verdict, and the time of each stage; the map's fill rate against `config`, the
/// configuration that ran. Errors: stdout cannot be written ([`crate::console`]).
pub fn print_outcome(
    o: &FrameOutcome,
    config: &Config,
    perturb_seed: Option<u64>,
) -> anyhow::Result<()> {
    match (&o.perturbation, perturb_seed) {
        (Some(p), Some(seed)) => outln!(
            "perturbation (seed {seed}): yaw {:.2} deg, x {:.3} m, y {:.3} m",
            p.yaw_rad.to_degrees(),
            p.tx_m,
            p.ty_m
        )?,
        _ => outln!("no perturbation: registering the frame as recorded")?,
    }
    if let Some(f) = &o.front {
        outln!(
            "front end: {} rings ({:?}), fill {:.1} %, {} reflectance and {} camera edge pixels",
            f.laser_ids.rings,
            f.laser_ids.method,
            100.0 * f.projection.fill_rate(&config.projection),
            f.edges_r.selected,
            f.edges_c.selected
        )?;
    }
    if let Some(w) = &o.window {
        let err = w.error_columns.map_or(String::new(), |e| {
            format!(", {e:.0} columns from the true window")
        });
        outln!(
            "window ({:?}): columns {}..{} of the map, confidence {:.2}{err}: {}",
            w.mode,
            w.start,
            w.start + w.width,
            w.confidence,
            if w.used {
                format!("{} LiDAR edge pixels inside it", w.edges)
            } else {
                "below the threshold, the whole map is matched".into()
            }
        )?;
    }
    match o.true_correspondences {
        Some(t) => outln!(
            "{} matches, {} correspondences, {t} of them true (within the RANSAC threshold of the ground truth)",
            o.matches, o.correspondences
        )?,
        None => outln!(
            "{} matches, {} correspondences",
            o.matches, o.correspondences
        )?,
    }
    match &o.gt {
        Some(gt) => outln!("ground truth (LiDAR -> camera):\n{}", fmt_pose(gt))?,
        None => outln!("ground truth: unknown (no extrinsic given)")?,
    }
    if let Some(p) = &o.prior {
        outln!(
            "rig prior{}: camera azimuth {:.2} deg, pitch {:.2}, roll {:.2} (confidence {:.2}, {} LiDAR edges in view{})",
            if config.prior.nominal.is_some() {
                " (the nominal extrinsic of --prior)"
            } else {
                ""
            },
            p.psi_deg,
            p.pitch_deg,
            p.roll_deg,
            p.confidence,
            p.in_view,
            if p.full_circle { ", full-circle search" } else { "" }
        )?;
        if let Some(line) = hypotheses_line(p) {
            outln!("{line}")?;
        }
        if p.level_doubtful {
            outln!(
                "  doubtful: the edges stand only {:.2} standard errors above chance there (below {}): \
                 the camera may be pitched or rolled beyond --tilt-tolerance, or the azimuth wrong",
                p.standing,
                eepnet_core::prior::search::LEVEL_DOUBT_STANDING
            )?;
        }
        if let Some(e) = &p.error {
            outln!(
                "  prior alone: RRE {:.4} deg (geodesic {:.4}), RTE {:.4} m{}",
                e.rre_deg,
                e.geodesic_deg,
                e.rte_m,
                p.psi_error_deg
                    .map_or(String::new(), |d| format!(", azimuth off by {d:+.2} deg"))
            )?;
        }
    }
    match &o.result {
        Ok(r) => {
            outln!(
                "estimate (from {}):\n{}",
                match r.source {
                    PoseSource::Prior => "the rig prior",
                    PoseSource::Matching => "matching",
                },
                fmt_pose(&r.pose)
            )?;
            if let Some(e) = &o.error {
                let verdict = if e.is_accurate() {
                    "accurate"
                } else {
                    "NOT accurate"
                };
                outln!(
                    "RRE {:.4} deg (geodesic {:.4}), RTE {:.4} m: {verdict} by the paper's rule (RRE < 5 deg, RTE < 2 m)",
                    e.rre_deg, e.geodesic_deg, e.rte_m
                )?;
            }
            outln!(
                "{} inliers, RMS {:.2} px, {} RANSAC iterations",
                r.inliers,
                r.rms_px,
                r.iterations
            )?;
        }
        Err(e) => outln!("no pose: {e}")?,
    }
    let t = &o.timings_ms;
    outln!(
        "ms: front end {:.1}, CNN {:.1}, window {:.1}, azimuth {:.1}, prior {:.1}, matching {:.1}, correspondences {:.2}, pose {:.1}, total {:.1}",
        t.stage(Stage::FrontEnd),
        t.stage(Stage::Features),
        t.stage(Stage::Window),
        t.stage(Stage::Azimuth),
        t.stage(Stage::Prior),
        t.stage(Stage::Matching),
        t.stage(Stage::Correspondences),
        t.stage(Stage::Pose),
        t.total
    )
}

/// The JSON fields of one registration (`rre_deg`, `rte_m`, `inliers`, `matches`, `pose`,
/// `gt_pose` as row-major 4 x 4 LiDAR -> camera matrices, `timings_ms`, ...); each command adds
/// its own (frame, scene, picture).
pub fn outcome_json(o: &FrameOutcome) -> Map<String, Value> {
    let r = o.result.as_ref().ok();
    let mut m = Map::new();
    let mut put = |k: &str, v: Value| {
        m.insert(k.to_string(), v);
    };
    put("ok", json!(r.is_some()));
    put(
        "error",
        json!(o.result.as_ref().err().map(|e| e.to_string())),
    );
    put("rre_deg", json!(o.error.map(|e| e.rre_deg)));
    put("rte_m", json!(o.error.map(|e| e.rte_m)));
    put("geodesic_deg", json!(o.error.map(|e| e.geodesic_deg)));
    put("accurate", json!(o.error.map(|e| e.is_accurate())));
    put("inliers", json!(r.map_or(0, |r| r.inliers)));
    put("source", json!(r.map(|r| source_name(r.source))));
    put("prior", json!(o.prior));
    put(
        "prior_pose",
        json!(o.prior.map(|p| p.pose.to_row_major_4x4())),
    );
    put("rms_px", json!(r.map(|r| r.rms_px)));
    put("matches", json!(o.matches));
    put("correspondences", json!(o.correspondences));
    put("true_correspondences", json!(o.true_correspondences));
    put("window", json!(o.window));
    put("edges_in_view", json!(o.edges_in_view));
    put("pose", json!(r.map(|r| r.pose.to_row_major_4x4())));
    put("gt_pose", json!(o.gt.map(|g| g.to_row_major_4x4())));
    put("timings_ms", json!(o.timings_ms));
    put(
        "edges_reflectance",
        json!(o.front.map(|f| f.edges_r.selected)),
    );
    put("edges_camera", json!(o.front.map(|f| f.edges_c.selected)));
    put("rings", json!(o.front.map(|f| f.laser_ids.rings)));
    m
}

/// The azimuth hypotheses a weak azimuth tested, one line: each one's azimuth and merit, and
/// which went on; `None` when the estimate alone ran (a clear winner).
fn hypotheses_line(p: &PriorReport) -> Option<String> {
    let chosen = p.chosen_hypothesis?;
    let mut parts: Vec<String> = p
        .hypotheses
        .iter()
        .enumerate()
        .filter_map(|(i, h)| h.map(|h| (i, h)))
        .map(|(i, h)| {
            let psi = h.psi_deg.map_or("-".to_string(), |d| format!("{d:.2}"));
            let mark = matches!(chosen, ChosenReport::Azimuth(c) if usize::from(c) == i);
            format!(
                "{psi} deg merit {:.1}{}",
                h.merit,
                if mark { " (chosen)" } else { "" }
            )
        })
        .collect();
    if let Some(d) = &p.dense_hypothesis {
        let mark = matches!(chosen, ChosenReport::Dense(_));
        parts.push(format!(
            "dense merit {:.1}{}",
            d.merit,
            if mark { " (chosen)" } else { "" }
        ));
    }
    Some(format!(
        "  no clear winner: {} hypotheses tested: {}",
        parts.len(),
        parts.join(", ")
    ))
}
