//! The core's public entry points never panic on data: driven with arbitrary sizes, NaNs,
//! infinities, huge and denormal values, zero and negative focal lengths, short buffers and
//! nonsense settings, each returns a typed error or a result (proptest; a panic fails the case
//! and proptest shrinks it to a minimal input).
//!
//! Covered: `Registrar::new` on arbitrary configurations and `Registrar::register` on arbitrary
//! sweeps, rings, images, intrinsics and descriptor maps (the whole frame: laser ids,
//! projection, wavelet, edges, sampling, matching, correspondences, RANSAC); the matching
//! layer's constructors and both entry points with arbitrary descriptors, weights and scratch
//! lengths; RANSAC, EPnP (both solvers) and LM refinement on arbitrary correspondences and
//! settings; pose construction and the metrics. Cases per property: `PROPTEST_CASES` (default
//! below), so CI stays quick and a longer soak is one variable away.

use eepnet_core::frontend::DenseDescriptors;
use eepnet_core::geometry::Subset;
use eepnet_core::matching::{self, MatchingLayer};
use eepnet_core::pipeline::{
    CameraFrame, Config, DenseFeatures, Frame, KnownFeatures, NetworkOutput, Registrar, Sweep,
    WorkspaceLengths, BUFFERS,
};
use eepnet_core::pose::epnp;
use eepnet_core::pose::ransac::{self, RansacConfig};
use eepnet_core::pose::refine::{refine_lm, LmConfig};
use eepnet_core::pose::sampler::Sampling;
use eepnet_core::protocol::metrics::{self, RegistrationError};
use eepnet_core::{Correspondence, Intrinsics, Pose};
use eepnet_host::run::workspace::HostWorkspace;
use proptest::prelude::*;

/// The size functions of an accepted `c`, against exact (`u128`) arithmetic and each other.
fn check_sizes(c: &Config) -> Result<(), TestCaseError> {
    let wide = |x: usize| x as u128;
    let (nr, nc, dim) = (
        c.reflectance_edges.max_pixels,
        c.camera_edges.max_pixels,
        c.descriptor_dim,
    );
    let map = c.map_len();
    prop_assert_eq!(
        wide(map),
        wide(c.projection.height) * wide(c.projection.width)
    );
    let crop = c.crop_len();
    prop_assert_eq!(wide(crop), wide(c.crop.height) * wide(c.crop.width));
    prop_assert_eq!(c.scratch_len(), map.max(crop));
    prop_assert_eq!(c.max_reflectance_edges(), nr);
    prop_assert_eq!(c.max_camera_edges(), nc);
    prop_assert_eq!(c.max_matches(), nr.min(nc));
    // The descriptor buffers hold every edge pixel's descriptor, rounded up to whole tiles
    // (a few rows or columns, never a second copy).
    for (len, n) in [(c.desc_r_len(), nr), (c.desc_c_len(), nc)] {
        prop_assert_eq!(len % dim, 0);
        prop_assert!(
            len / dim >= n && len / dim < n + 64,
            "{} for {} x {}",
            len,
            n,
            dim
        );
    }
    // The matching scratch serves the dense layer in place or the corridors, whichever needs
    // more (matching in place needs no more than matching into a copy), and before matching
    // the azimuth search's packed points; its index scratch holds one entry a row and a column
    // at least, the corridors' marks and row index, and the packed points' column index.
    let guided = matching::corridor_f32_len(nr, nc, dim);
    prop_assert_eq!(
        c.match_scratch_len(),
        matching::scratch_f32_len_in_place(nr, nc, dim).max(guided)
    );
    prop_assert!(c.match_scratch_len() <= matching::scratch_f32_len(nr, nc, dim).max(guided));
    prop_assert!(wide(c.match_index_len()) >= wide(nr) + wide(nc));
    prop_assert!(c.match_index_len() >= matching::corridor_u32_len(nr, nc));
    prop_assert!(c.match_scratch_len() >= eepnet_core::prior::level_points::xyz_len(nr));
    prop_assert!(
        c.match_index_len()
            >= eepnet_core::prior::level_points::column_index_len(c.projection.width)
    );
    // The workspace's lengths are the functions', buffer by buffer.
    let n = c.workspace_lengths();
    let m = c.max_matches();
    // Room for a second back-end run only where a frame can test more than one hypothesis.
    let several = c.prior.enabled && (c.prior.hypotheses > 1 || c.prior.dense_when_weak);
    let kept = if several { m } else { 0 };
    prop_assert_eq!(c.kept_len(), kept);
    let expected = [
        c.max_points,
        map,
        map,
        c.scratch_len(),
        crop,
        nr,
        nc,
        c.desc_r_len(),
        c.desc_c_len(),
        c.match_scratch_len(),
        c.match_index_len(),
        m,
        m,
        m,
        m,
        5 * m,
        kept,
        kept,
        kept,
        kept,
    ];
    let lengths = n.into_array();
    prop_assert_eq!(lengths, expected);
    let elements = WorkspaceLengths::ELEMENTS.into_array();
    prop_assert_eq!(lengths.len(), BUFFERS);
    // Bytes: the exact sum of the parts, and addressable on a 32-bit target (every buffer
    // under `isize::MAX` there, the whole workspace under 4 GiB).
    let parts: Vec<u128> = lengths
        .iter()
        .zip(&elements)
        .map(|(&len, &(size, _))| wide(len) * wide(size))
        .collect();
    let total: u128 = parts.iter().sum();
    prop_assert_eq!(wide(c.workspace_bytes()), total);
    prop_assert_eq!(n.bytes(), c.workspace_bytes());
    prop_assert!(parts.iter().all(|&b| b <= i32::MAX as u128), "{:?}", parts);
    prop_assert!(total <= u32::MAX as u128, "{} bytes", total);
    // The arena: each buffer aligned for its type, in order, not overlapping the next, and
    // padding of less than one alignment a buffer.
    for start in [0usize, 1, 7] {
        let (offsets, end) = n.arena(start);
        let offsets = offsets.into_array();
        let mut at = start as u128;
        let mut padding = 0u128;
        for ((&offset, &(_, align)), &bytes) in offsets.iter().zip(&elements).zip(&parts) {
            prop_assert_eq!(offset % align, 0);
            prop_assert!(wide(offset) >= at && wide(offset) < at + wide(align));
            padding += wide(offset) - at;
            at = wide(offset) + bytes;
        }
        prop_assert_eq!(wide(end), at);
        prop_assert_eq!(wide(end), wide(start) + total + padding);
    }
    Ok(())
}

/// An `f32` that is usually ordinary and often hostile.
fn wild_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => -100.0f32..100.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(f32::MAX),
        1 => Just(-f32::MAX),
        1 => Just(f32::MIN_POSITIVE / 8.0),
        1 => Just(0.0f32),
        1 => any::<f32>(),
    ]
}

/// An `f64` that is usually ordinary and often hostile.
fn wild_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -2000.0f64..2000.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(1e-310f64),
        1 => Just(0.0f64),
        1 => any::<f64>(),
    ]
}

fn intrinsics() -> impl Strategy<Value = Intrinsics> {
    prop_oneof![
        3 => (100.0f64..1500.0, 100.0f64..1500.0, 0.0f64..1300.0, 0.0f64..400.0)
            .prop_map(|(fx, fy, cx, cy)| Intrinsics { fx, fy, cx, cy }),
        1 => (wild_f64(), wild_f64(), wild_f64(), wild_f64())
            .prop_map(|(fx, fy, cx, cy)| Intrinsics { fx, fy, cx, cy }),
    ]
}

/// Sweeps: mostly a plausible street (points 2 to 80 m around the sensor, with intensities),
/// with hostile values sprinkled in.
fn points(max: usize) -> impl Strategy<Value = Vec<[f32; 4]>> {
    let plausible = (-80.0f32..80.0, -80.0f32..80.0, -3.0f32..3.0, 0.0f32..1.0)
        .prop_map(|(x, y, z, i)| [x, y, z, i]);
    let wild =
        (wild_f32(), wild_f32(), wild_f32(), wild_f32()).prop_map(|(x, y, z, i)| [x, y, z, i]);
    prop::collection::vec(prop_oneof![12 => plausible, 1 => wild], 0..max)
}

/// Correspondences in front of a camera with some garbage.
fn correspondences(max: usize) -> impl Strategy<Value = Vec<Correspondence>> {
    let plausible = (
        -20.0f64..20.0,
        -3.0f64..3.0,
        2.0f64..80.0,
        0.0f64..1242.0,
        0.0f64..375.0,
    )
        .prop_map(|(x, y, z, u, v)| Correspondence::new([x, y, z], [u, v]));
    let wild = (wild_f64(), wild_f64(), wild_f64(), wild_f64(), wild_f64())
        .prop_map(|(x, y, z, u, v)| Correspondence::new([x, y, z], [u, v]));
    prop::collection::vec(prop_oneof![8 => plausible, 1 => wild], 0..max)
}

fn ransac_config() -> impl Strategy<Value = RansacConfig> {
    (
        prop_oneof![3 => 0.5f64..20.0, 1 => wild_f64()],
        prop_oneof![3 => 0.5f64..0.999, 1 => wild_f64()],
        prop_oneof![3 => 1u32..200, 1 => any::<u32>().prop_map(|v| v % 5000)],
        0usize..9,
        0usize..40,
        any::<u64>(),
        any::<bool>(),
        any::<bool>(),
        prop_oneof![
            Just(Sampling::Uniform),
            (0u32..3000).prop_map(|g| Sampling::Prosac { growth_samples: g })
        ],
    )
        .prop_map(
            |(
                threshold_px,
                confidence,
                max_iterations,
                sample_size,
                min_inliers,
                seed,
                refine,
                sprt,
                sampling,
            )| {
                RansacConfig {
                    threshold_px,
                    confidence,
                    max_iterations,
                    sample_size,
                    min_inliers,
                    seed,
                    sampling,
                    refine,
                    sprt: if sprt { RansacConfig::PAPER.sprt } else { None },
                    ..RansacConfig::PAPER
                }
            },
        )
}

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(24)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    /// Any configuration: a registrar or `InvalidConfig`, and on every configuration it accepts
    /// the size functions (what a caller sizes buffers with) return without overflow, agree with
    /// each other and with exact arithmetic, and give a workspace that a 32-bit target can
    /// address. Each size is drawn anywhere in `usize`, within its ceiling, or at the ceiling,
    /// so that about half the cases are accepted and the largest accepted ones are among them.
    #[test]
    fn registrar_new_on_any_config(
        sizes in prop::array::uniform8(any::<usize>()),
        modes in prop::array::uniform8(prop_oneof![1 => Just(0u8), 6 => Just(1u8), 3 => Just(2u8)]),
    ) {
        let ceilings = [
            Config::MAX_POINTS,
            Config::MAX_DESCRIPTOR_DIM,
            Config::MAX_EDGES,
            Config::MAX_EDGES,
            Config::MAX_SIDE,
            Config::MAX_SIDE,
            Config::MAX_SIDE,
            Config::MAX_SIDE,
        ];
        let v: Vec<usize> = (0..8)
            .map(|i| match modes[i] {
                0 => sizes[i],
                // Up to one past the ceiling, so the bound itself is tested.
                1 => sizes[i] % (ceilings[i] + 2),
                _ => ceilings[i] - sizes[i] % 2,
            })
            .collect();
        let mut c = Config::KITTI;
        c.max_points = v[0];
        c.descriptor_dim = v[1];
        c.reflectance_edges.max_pixels = v[2];
        c.camera_edges.max_pixels = v[3];
        c.projection.height = v[4];
        c.projection.width = v[5];
        c.crop.height = v[6];
        c.crop.width = v[7];
        let accepted = Registrar::new(c).is_ok();
        prop_assert_eq!(accepted, c.validate().is_ok());
        // An accepted configuration is within every ceiling and has no zero size.
        let within = v.iter().zip(&ceilings).all(|(x, m)| x <= m);
        prop_assert!(!accepted || (within && v.iter().all(|&x| x > 0)), "{:?}", v);
        if accepted {
            check_sizes(&c)?;
        }
    }
    /// The whole frame on arbitrary inputs: a registration or a typed error.
    #[test]
    fn register_on_any_frame(
        pts in points(6000),
        rings in prop::option::of(prop::collection::vec(any::<u16>(), 0..6000)),
        (width, height) in prop_oneof![
            3 => Just((1242usize, 375usize)),
            1 => (0usize..1400, 0usize..500),
        ],
        rgb_short in 0usize..3,
        rgb_seed in any::<u64>(),
        k in intrinsics(),
        (fc, fh, fw, fs) in prop_oneof![
            3 => Just((64usize, 40usize, 128usize, 4usize)),
            1 => (0usize..80, 0usize..50, 0usize..140, 0usize..6),
        ],
        desc_value in wild_f32(),
        weight_value in wild_f32(),
        pixel_major in any::<bool>(),
    ) {
        let config = Config::KITTI;
        let registrar = Registrar::new(config).unwrap();
        let mut host = HostWorkspace::new(&config);
        let mut ws = host.view().unwrap();
        // A textured image (so both sides find edge pixels), cut short on some cases.
        let mut s = rgb_seed | 1;
        let mut rgb: Vec<u8> = (0..width * height * 3)
            .map(|i| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                if (i / 3 / 16) % 2 == 0 { (s & 0xff) as u8 } else { 0 }
            })
            .collect();
        rgb.truncate(rgb.len().saturating_sub(rgb_short));
        let camera = CameraFrame { rgb: &rgb, width, height, intrinsics: k };
        let sweep = Sweep { points: &pts, rings: rings.as_deref() };
        let n_r = fc * 16 * 256;
        let n_c = fc * fh * fw;
        let mut data_r: Vec<f32> = (0..n_r).map(|i| ((i % 7) as f32 - 3.0) * 0.1).collect();
        let mut data_c: Vec<f32> = (0..n_c).map(|i| ((i % 5) as f32 - 2.0) * 0.1).collect();
        if let Some(v) = data_r.get_mut(n_r / 2) { *v = desc_value; }
        if let Some(v) = data_c.get_mut(n_c / 3) { *v = desc_value; }
        // Either layout: the pixel-major one is what the host's CNN hands the core.
        let (refl, cam) = if pixel_major {
            (DenseDescriptors::pixel_major(&data_r, fc, 16, 256, fs), DenseDescriptors::pixel_major(&data_c, fc, fh, fw, fs))
        } else {
            (DenseDescriptors::new(&data_r, fc, 16, 256, fs), DenseDescriptors::new(&data_c, fc, fh, fw, fs))
        };
        let mut weights = vec![0.01f32; matching::weights_len(config.descriptor_dim)];
        weights[3] = weight_value;
        if let (Ok(reflectance), Ok(camera_desc)) = (refl, cam) {
            // The core builds the matching layer from the network's weights and refuses bad
            // ones with a typed error.
            let mut network = KnownFeatures(NetworkOutput {
                features: DenseFeatures { reflectance, camera: camera_desc },
                weights: &weights,
                window: None,
            });
            let r = registrar.register(&mut ws, &Frame::recorded(sweep, camera), &mut network);
            if let Ok(reg) = r {
                prop_assert!(reg.pose.is_finite());
                prop_assert!(reg.correspondences <= reg.matches);
            }
        } else {
            // The front end alone still must not panic.
            let _ = registrar.front_end(&mut ws, &sweep, &camera);
        }
    }

    /// The matching layer on arbitrary descriptors, weights and scratch lengths.
    #[test]
    fn matching_on_any_descriptors(
        dim in 0usize..24,
        n_r in 0usize..70,
        n_c in 0usize..70,
        extra_r in 0usize..3,
        d_r_vals in prop::collection::vec(wild_f32(), 1..8),
        w_vals in prop::collection::vec(wild_f32(), 1..8),
        threshold in wild_f32(),
        scratch_cut in 0usize..4,
        out_cut in 0usize..3,
        big in any::<bool>(),
    ) {
        let wl = matching::weights_len(dim);
        let weights: Vec<f32> = (0..wl + usize::from(dim == 3)).map(|i| {
            let v = w_vals[i % w_vals.len()];
            match (v.is_finite(), big) {
                (true, true) => v * 1e18,
                (true, false) => v,
                // Keep most weights finite, so that the layer is built and the kernels run.
                (false, _) if i % 5 == 0 => v,
                (false, _) => 0.1,
            }
        }).collect();
        let layer = MatchingLayer::new(dim, &weights).and_then(|l| l.with_threshold(threshold));
        let Ok(layer) = layer else { return Ok(()); };
        let c = dim;
        let d_r: Vec<f32> = (0..n_r * c + extra_r).map(|i| d_r_vals[i % d_r_vals.len()]).collect();
        let d_c: Vec<f32> = (0..n_c * c).map(|i| ((i * 7919) % 13) as f32 * 0.1 - 0.6).collect();
        let nr = d_r.len().checked_div(c).unwrap_or(0);
        let need = matching::scratch_f32_len(nr, n_c, c);
        let mut scratch = vec![0.0f32; need.saturating_sub(scratch_cut)];
        let mut index = vec![0u32; matching::scratch_u32_len(nr, n_c)];
        let mut out = vec![matching::Match::default(); nr.min(n_c).saturating_sub(out_cut)];
        let r = layer.match_into(&d_r, &d_c, &mut scratch, &mut index, &mut out);
        if let Ok(n) = r {
            for m in &out[..n] {
                prop_assert!((m.r as usize) < nr && (m.c as usize) < n_c);
                prop_assert!(m.score >= 0.0 && m.score <= 1.0);
            }
        }
        // In place, with buffers that may be too short.
        let mut pr = d_r.clone();
        pr.resize(matching::packed_rows_len(n_r, c).saturating_sub(extra_r), 0.0);
        let mut pc = d_c.clone();
        pc.resize(matching::packed_cols_len(n_c, c), 0.0);
        let mut scratch = vec![0.0f32; matching::scratch_f32_len_in_place(n_r, n_c, c).saturating_sub(scratch_cut)];
        let mut out = vec![matching::Match::default(); n_r.min(n_c)];
        let _ = layer.match_in_place(&mut pr, n_r, &mut pc, n_c, &mut scratch, &mut index, &mut out);
    }

    /// RANSAC on arbitrary correspondences, intrinsics, settings and inlier buffers, with EPnP
    /// hypotheses or with hypotheses from an arbitrary (finite) guide pose.
    #[test]
    fn ransac_on_any_correspondences(
        corr in correspondences(400),
        k in intrinsics(),
        cfg in ransac_config(),
        short in 0usize..2,
        guide in prop::option::of(prop::collection::vec(wild_f64(), 12)),
    ) {
        let mut inliers = vec![false; corr.len().saturating_sub(short)];
        let mut columns = vec![0.0; ransac::columns_len(corr.len()).saturating_sub(short)];
        if let Ok(out) = ransac::estimate(&corr, &k, &cfg, &mut inliers, &mut columns) {
            prop_assert!(out.pose.is_finite());
            prop_assert!(out.inliers <= corr.len());
        }
        let guided = RansacConfig { hypotheses: ransac::HypothesisSource::FromGuide, ..cfg };
        let guide = guide.and_then(|g| Pose::from_row_major_3x4(&g.try_into().unwrap()));
        if let Ok(out) = ransac::estimate_near(&corr, &k, &guided, guide.as_ref(), &mut inliers, &mut columns) {
            prop_assert!(out.pose.is_finite());
            prop_assert!(out.inliers <= corr.len());
        }
    }

    /// EPnP (general and five-point kernel) and LM refinement on arbitrary subsets.
    #[test]
    fn epnp_and_refinement_on_any_subset(
        corr in correspondences(40),
        k in intrinsics(),
        idx in prop::collection::vec(0usize..60, 0..12),
        mask in prop::collection::vec(any::<bool>(), 0..50),
        rot in (wild_f64(), wild_f64(), wild_f64()),
        t in (wild_f64(), wild_f64(), wild_f64()),
        iters in 0u32..30,
        tol in wild_f64(),
        lambda in wild_f64(),
    ) {
        for subset in [Subset::All, Subset::Indices(&idx), Subset::Mask(&mask)] {
            let _ = epnp::solve(&corr, subset, &k);
            let _ = epnp::solve_minimal(&corr, subset, &k);
            let _ = epnp::mean_sq_error(&corr, subset, &k, &Pose::identity());
            let initial = Pose::from_axis_angle(
                nalgebra::Vector3::new(rot.0 % 10.0, rot.1 % 10.0, rot.2 % 10.0),
                nalgebra::Vector3::new(t.0, t.1, t.2),
            );
            let lm = LmConfig { max_iterations: iters, relative_tolerance: tol, initial_lambda: lambda };
            if let Ok(r) = refine_lm(&corr, subset, &k, &initial, &lm) {
                prop_assert!(r.pose.is_finite());
            }
        }
    }

    /// Poses from arbitrary matrices and the metrics between arbitrary poses.
    #[test]
    fn poses_and_metrics_on_any_matrix(m in prop::collection::vec(wild_f64(), 12), n in prop::collection::vec(wild_f64(), 12)) {
        let a: [f64; 12] = m.try_into().unwrap();
        let b: [f64; 12] = n.try_into().unwrap();
        if let (Some(p), Some(q)) = (Pose::from_row_major_3x4(&a), Pose::from_row_major_3x4(&b)) {
            let e = RegistrationError::between(&p, &q);
            let _ = (e.is_accurate(), e.is_bad());
            let _ = metrics::geodesic_deg(&p, &q);
            let _ = metrics::euler_xyz(p.rotation.matrix());
            let _ = p.compose(&q.inverse()).to_row_major_4x4();
        }
    }
}
