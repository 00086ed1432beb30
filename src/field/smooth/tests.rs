use super::band::*;
use super::dots::{chunk_dots, Dots};
use super::mprgp::*;
use super::samples::*;
use super::*;
use crate::field::block_grid::BlockGrid;
use crate::field::blocks::ActiveBlocks;
use crate::field::{pad_mask, signed_distance};
use glam::{DMat4, DVec3};

/// A solve's stopping rule.
fn stop(tolerance: f64, iterations: usize) -> Stop {
    Stop {
        tolerance,
        iterations,
    }
}

fn wall() -> Mask {
    pad_mask(
        &Mask::from_fn([16, 12, 12], DMat4::IDENTITY, |i, _, _| i >= 8),
        2,
    )
}

/// The chamfer distance, the band and its round-0 boundary values (distances to the voxel
/// faces) of a padded mask.
fn face_distances(m: &Mask) -> (BlockGrid<f32>, Band, Vec<f64>) {
    let g = BlockGrid::from_dense(m.dims, &signed_distance(m));
    let band = Band::new(
        m,
        &g,
        DEFAULT_BAND,
        DEFAULT_THIN_WEIGHT,
        &ActiveBlocks::all(m),
        None,
    );
    let faces = face_samples(&band);
    let near = band.nearest_samples(&faces);
    let d = band.signed_distances(&faces, &near);
    (g, band, d)
}

#[test]
fn face_distances_of_a_wall_are_exact() {
    let m = wall();
    let (_, band, d) = face_distances(&m);
    for (u, &du) in d.iter().enumerate().skip(band.n_unknown) {
        let c = band.coords(u);
        if c[0] > 13 || (c[1] as f64 - 7.5).abs() > 1.0 || (c[2] as f64 - 7.5).abs() > 1.0 {
            continue; // nearer the faces at the volume border or the far side
        }
        // The wall is at padded x = 9.5.
        let want = 9.5 - c[0] as f64;
        assert!((du - want).abs() < 1e-9, "{c:?}: {du} vs {want}");
    }
}

#[test]
fn face_distances_of_a_block_match_the_chamfer_distance_near_faces() {
    let m = pad_mask(
        &Mask::from_fn([40, 40, 40], DMat4::IDENTITY, |i, j, k| {
            (12..30).contains(&i) && (11..29).contains(&j) && (11..29).contains(&k)
        }),
        2,
    );
    let (g, band, d) = face_distances(&m);
    // Off the band (|g| > 3, next to the faces' middles or the edges), chamfer and Euclidean
    // distances agree to a few percent.
    for (u, &du) in d.iter().enumerate().skip(band.n_unknown) {
        let gv = f64::from(g[band.voxel[u] as usize]);
        assert!((du - gv).abs() <= 0.1 * gv.abs() + 0.05, "{du} vs {gv}");
    }
}

#[test]
fn edge_root_of_a_cubic() {
    // h(t) = (t − 0.3)(1 + t²): a Hermite cubic with h(0) = −0.3, h(1) = 1.4.
    let h = |t: f64| (t - 0.3) * (1.0 + t * t);
    let hd = |t: f64| 1.0 + 3.0 * t * t - 0.6 * t;
    let t = bracketed_root(h, hd, h(0.0), h(1.0));
    assert!((t - 0.3).abs() < 1e-12, "{t}");
    // A linear one from the other side.
    let t = bracketed_root(|t| 0.25 - t, |_| -1.0, 0.25, -0.75);
    assert!((t - 0.25).abs() < 1e-12);
}

/// A small band around a sphere of radius 4.5 in a 16³ grid.
fn small_case() -> (Mask, Band, Vec<f64>) {
    let m = pad_mask(
        &Mask::from_fn([16, 16, 16], DMat4::IDENTITY, |i, j, k| {
            let d = DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(7.6, 7.3, 7.9);
            d.length() <= 4.5
        }),
        2,
    );
    let (_, band, d) = face_distances(&m);
    (m, band, d)
}

#[test]
fn sparse_columns_match_the_operator() {
    // The run-layout operator of `stencil` against the columns found through the region index.
    for case in [small_case().1, thin_case()] {
        let band = case;
        let n = band.n_unknown;
        let mut sc = band.stencil.scratch();
        let zeros = vec![0.0; n];
        let dots = Dots {
            g: &zeros,
            f: &zeros,
            m: 0.0,
        };
        // Columns across the band and, where there are any, of unknowns with an edge term.
        let mut columns = vec![0, n / 3, n / 2, n - 1];
        columns.extend(
            band.stencil
                .edges
                .iter()
                .step_by(7)
                .map(|e| e.compact as usize),
        );
        for i in columns {
            // The operator runs in single precision on directions: equal to its rounding.
            let mut e = vec![0.0f32; n];
            e[i] = 1.0;
            let mut y = vec![0.0f32; n];
            sc.x.iter_mut().for_each(|v| *v = 0.0);
            band.apply(&e, &mut y, &mut sc, &dots);
            let mut col = vec![0.0; n];
            band.add_column(i, 1.0, &mut col);
            for j in 0..n {
                assert!(
                    (y[j] as f64 - col[j]).abs() <= 1e-6 * col[j].abs().max(1.0),
                    "column {i}, row {j}: {} against {}",
                    y[j],
                    col[j]
                );
            }
        }
    }
}

/// A band with thin structures (a one-voxel plate and a rod), so the edge term is in the operator.
fn thin_case() -> Band {
    let m = pad_mask(
        &Mask::from_fn([18, 18, 18], DMat4::IDENTITY, |i, j, k| {
            (k == 5 && (3..15).contains(&i) && (3..15).contains(&j))
                || (i == 9 && j == 12 && (7..16).contains(&k))
        }),
        2,
    );
    let band = face_distances(&m).1;
    assert!(!band.stencil.edges.is_empty());
    band
}

#[test]
fn solver_keeps_the_constraints_and_reaches_the_optimum() {
    let (_, band, d) = small_case();
    let m = DEFAULT_MARGIN;
    let fixed = band.shifted(&d, 0.0, m);
    let mut f = fixed[..band.n_unknown].to_vec();
    let rr = solve(
        &band,
        &fixed,
        &[],
        &mut f,
        m,
        stop(1e-9, 20_000),
        &NoProgress,
    )
    .unwrap();
    assert!(rr.projected_gradient <= 1e-9, "{rr:?}");
    assert!(rr.max_violation <= 0.0);
    assert!(rr.energy < 0.5 * rr.initial_energy, "{rr:?}");
    assert!(rr.active > 0);
    // Plain projected gradient descent from the same start reaches the same energy.
    let mut h = fixed[..band.n_unknown].to_vec();
    let mut sc = band.stencil.scratch();
    let step = 1.0 / band.norm_bound();
    let mut grad = vec![0.0; band.n_unknown];
    for _ in 0..60_000 {
        band.gradient(&h, &fixed, &[], &mut grad, &mut sc);
        for u in 0..band.n_unknown {
            let sg = band.sigma(u);
            let v = h[u] - step * grad[u];
            h[u] = if sg * v < m { sg * m } else { v };
        }
    }
    let e_pg = band.energy(&h, &fixed, &[], &mut sc);
    assert!(
        (e_pg - rr.energy).abs() <= 1e-6 * rr.energy && rr.energy <= e_pg * (1.0 + 1e-9),
        "MPRGP {} vs projected gradient {e_pg}",
        rr.energy
    );
}

/// The nearest sample of every region voxel by brute force, and how much farther `near`'s
/// samples are: (voxels more than 1e-9 farther, the largest excess).
fn excess_over_the_nearest(band: &Band, samples: &[Sample], near: &[u32]) -> (usize, f64) {
    let (mut farther, mut worst) = (0, 0.0f64);
    for (u, &id) in near.iter().enumerate() {
        let p = band.position(u);
        let exact = samples
            .iter()
            .map(|s| (s.pos - p).length())
            .fold(f64::INFINITY, f64::min);
        let got = (samples[id as usize].pos - p).length();
        if got > exact + 1e-9 {
            farther += 1;
            worst = worst.max(got - exact);
        }
    }
    (farther, worst)
}

#[test]
fn nearest_samples_are_the_nearest() {
    // An off-grid sphere at 0.8×0.8×2.0 and an isotropic ellipsoid; round 0's samples on the
    // faces, then the crossings of a field on the same edges (the distance g). Against brute
    // force: every voxel of the ellipsoid gets its nearest sample, and all but a few of the
    // sphere's (where samples of its top and bottom are about equally near), a fraction of a
    // voxel farther. Propagation alone, without the descent, misses one voxel in twelve on the
    // sphere and some of the ellipsoid's crossings.
    for (spacing, radii) in [
        ([0.8, 0.8, 2.0], [7.3, 7.3, 7.3]),
        ([1.0; 3], [9.2, 6.3, 4.7]),
    ] {
        let anisotropic = spacing[2] != spacing[0];
        let dims = [26, 26, 14];
        let affine = DMat4::from_scale(DVec3::from(spacing));
        let centre = DVec3::new(10.3, 10.6, 5.2) * DVec3::from(spacing);
        let m = pad_mask(
            &Mask::from_fn(dims, affine, |i, j, k| {
                let p = DVec3::new(i as f64, j as f64, k as f64) * DVec3::from(spacing) - centre;
                (p / DVec3::from(radii)).length_squared() <= 1.0
            }),
            2,
        );
        let (g, band, _) = face_distances(&m);
        let faces = face_samples(&band);
        let crossings = edge_samples(&band, &g);
        for samples in [&faces, &crossings] {
            let near = band.nearest_samples(samples);
            let (farther, worst) = excess_over_the_nearest(&band, samples, &near);
            let allowed = if anisotropic { band.len() / 100 } else { 0 };
            assert!(
                farther <= allowed && worst < 0.25,
                "{spacing:?}: {farther} of {} voxels up to {worst} farther than their nearest",
                band.len()
            );
            let propagated = band.propagate_nearest(samples);
            let missed = excess_over_the_nearest(&band, samples, &propagated).0;
            if anisotropic {
                assert!(missed * 20 > band.len(), "{missed}");
            }
        }
        if !anisotropic {
            let propagated = band.propagate_nearest(&crossings);
            assert!(excess_over_the_nearest(&band, &crossings, &propagated).0 > 0);
        }
    }
}

#[test]
fn a_new_shift_moves_the_start_with_it() {
    // A wall's solution moved by a change of the shift starts the shifted problem far nearer
    // its optimum than the solution left where it was (not at it: the voxels at their bound
    // beside the volume's border stay there).
    let m = wall();
    let (_, band, d) = face_distances(&m);
    let margin = DEFAULT_MARGIN;
    let fixed = band.shifted(&d, 0.0, margin);
    let mut f = fixed[..band.n_unknown].to_vec();
    solve(
        &band,
        &fixed,
        &[],
        &mut f,
        margin,
        stop(1e-10, 20_000),
        &NoProgress,
    )
    .unwrap();
    let shifted = band.shifted(&d, 0.1, margin);
    let mut moved = f.clone();
    band.move_start(&mut moved, &shifted, &fixed);
    // The energy of a start (projected onto the constraints) above the optimum's.
    let mut optimum = f.clone();
    let best = solve(
        &band,
        &shifted,
        &[],
        &mut optimum,
        margin,
        stop(1e-10, 20_000),
        &NoProgress,
    )
    .unwrap()
    .energy;
    let excess = |mut f: Vec<f64>| {
        solve(
            &band,
            &shifted,
            &[],
            &mut f,
            margin,
            stop(1.0, 0),
            &NoProgress,
        )
        .unwrap()
        .initial_energy
            - best
    };
    let (moved, kept) = (excess(moved), excess(f));
    assert!(kept > 1.0, "{kept}");
    assert!(moved < 0.25 * kept, "moved {moved}, kept {kept}");
}

#[test]
fn thin_plates_are_thin_and_spheres_are_not() {
    let plate = pad_mask(
        &Mask::from_fn([20, 20, 9], DMat4::IDENTITY, |i, j, k| {
            k == 4 && (3..17).contains(&i) && (3..17).contains(&j)
        }),
        2,
    );
    let g = BlockGrid::from_dense(plate.dims, &signed_distance(&plate));
    let v = plate.index(12, 12, 6);
    assert!(plate.inside[v]);
    assert_eq!(thinness(&plate, &g, v), 1.0);
    // The outside next to it is not thin.
    assert_eq!(thinness(&plate, &g, plate.index(12, 12, 7)), 0.0);
    let (m, band, _) = small_case();
    let g = BlockGrid::from_dense(m.dims, &signed_distance(&m));
    for u in 0..band.n_unknown {
        assert_eq!(thinness(&m, &g, band.voxel[u] as usize), 0.0);
    }
}

#[test]
fn line_volume_of_the_voxel_faces_is_the_voxel_count() {
    let (m, band, _) = small_case();
    let faces = face_samples(&band);
    assert!(line_volume_excess(&faces, &band, &m).abs() < 1e-9);
    // Moving every crossing outward by δ adds δ · (the dual faces' area) / 3 per axis.
    let delta = 0.1;
    let moved: Vec<Sample> = faces
        .iter()
        .map(|smp| {
            let mut s = *smp;
            let a = s.axis as usize;
            let outward = if m.inside[band.voxel[s.ends[0] as usize] as usize] {
                1.0
            } else {
                -1.0
            };
            s.pos[a] += outward * delta;
            s
        })
        .collect();
    let want = delta * faces.len() as f64 / 3.0;
    assert!((line_volume_excess(&moved, &band, &m) - want).abs() < 1e-9);
}

/// Time per call of the solver's kernels on the bundled bunny_256 (or the mask, inside = non-zero,
/// of the file TRICAST_KERNEL_FILE names; minimum of 20 calls, ms): a benchmark, not a check. `cargo test --release --lib kernel_times -- --ignored --nocapture`.
#[test]
#[ignore]
fn kernel_times() {
    use crate::volume::MaskRule;
    use std::time::Instant;
    // Another mask (inside: non-zero) with TRICAST_KERNEL_FILE.
    let path = std::env::var_os("TRICAST_KERNEL_FILE").map_or_else(
        || std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/bunny_256.nii.gz"),
        std::path::PathBuf::from,
    );
    let mask = crate::volume::load(&path)
        .expect("bunny")
        .mask(MaskRule::NonZero)
        .expect("mask");
    let m = pad_mask(&mask, crate::field::PAD);
    let g = BlockGrid::from_dense(m.dims, &signed_distance(&m));
    let blocks = ActiveBlocks::new(&m, 7);
    let t = Instant::now();
    let band = Band::new(&m, &g, DEFAULT_BAND, DEFAULT_THIN_WEIGHT, &blocks, None);
    println!("band: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    let t = Instant::now();
    let faces = face_samples(&band);
    let near = band.nearest_samples(&faces);
    println!("nearest samples: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    let d = band.signed_distances(&faces, &near);
    let fixed = band.shifted(&d, 0.0, DEFAULT_MARGIN);
    let f = fixed[..band.n_unknown].to_vec();
    let mut st = Mprgp::new(&band, &fixed, &[], &f, DEFAULT_MARGIN);
    let time = |name: &str, st: &mut Mprgp, k: &dyn Fn(&mut Mprgp)| {
        let mut best = f64::INFINITY;
        for _ in 0..20 {
            let t = Instant::now();
            k(st);
            best = best.min(t.elapsed().as_secs_f64());
        }
        println!("{name}: {:.2} ms", best * 1e3);
    };
    st.refresh_gradient();
    st.conjugate(0.0);
    time("gradient", &mut st, &|st| {
        st.refresh_gradient();
    });
    time("apply", &mut st, &|st| {
        st.apply();
    });
    time("scatter", &mut st, &|st| {
        st.band.stencil.scatter(&st.p, &mut st.directions.x);
    });
    time("laplacian", &mut st, &|st| {
        st.band
            .stencil
            .laplacian(&st.directions.x, &mut st.directions.q);
    });
    time("laplacian_t", &mut st, &|st| {
        st.band
            .stencil
            .laplacian_t(&st.directions.q, &st.directions.x, &mut st.ap, |_, _| ());
    });
    time("laplacian_t+dots", &mut st, &|st| {
        let dots = Dots {
            g: &st.g,
            f: &st.f,
            m: st.m,
        };
        st.band
            .stencil
            .laplacian_t(&st.directions.q, &st.directions.x, &mut st.ap, |y, base| {
                chunk_dots(y, base, &st.p, &dots)
            });
    });
    time("stats", &mut st, &|st| {
        st.stats();
    });
    time("conjugate", &mut st, &|st| st.conjugate(0.5));
    time("step", &mut st, &|st| {
        st.step(1e-9, Some(0.5));
    });
    // A whole solve of the default iteration cap from the distance, per iteration (more than
    // the kernels' minima: the solve's vectors together outgrow the cache, and its steps clamp).
    let mut f = fixed[..band.n_unknown].to_vec();
    let t = Instant::now();
    let rr = solve(
        &band,
        &fixed,
        &[],
        &mut f,
        DEFAULT_MARGIN,
        stop(0.0, 60),
        &NoProgress,
    )
    .unwrap();
    println!(
        "solve: {:.2} ms per iteration ({} iterations, {} expansions)",
        t.elapsed().as_secs_f64() * 1e3 / rr.iterations as f64,
        rr.iterations,
        rr.expansions
    );
}

#[test]
fn nearest_samples_of_thin_structures_are_the_nearest() {
    // The nearest samples against brute force on a sphere of radius 4.5, whose whole inside
    // is in the band: every voxel gets its nearest face sample; with the samples moved along
    // their edges all but a few (near the centre, where samples all round are about equally
    // near), a few hundredths of a voxel farther, found afresh or from the last answer.
    let (_, band, _) = small_case();
    let faces = face_samples(&band);
    let near = band.nearest_samples(&faces);
    let mut shifted = faces.clone();
    for (i, s) in shifted.iter_mut().enumerate() {
        s.pos[s.axis as usize] += 0.3 * ((i % 7) as f64 / 6.0 - 0.5);
    }
    let again = band.nearest_samples(&shifted);
    // From the last answer (the descent alone gets 96.9 % exact here, up to 0.29 voxel
    // farther: it stops in local minima inside the small sphere).
    let moved = band.nearest_samples_again(&shifted, &near);
    // (share exact, largest excess in voxels).
    for (samples, got, (share, excess)) in [
        (&faces, &near, (1.0, 0.0)),
        (&shifted, &again, (0.999, 0.05)),
        (&shifted, &moved, (0.999, 0.05)),
    ] {
        let mut exact = 0;
        let mut worst: f64 = 0.0;
        for u in 0..band.len() {
            let p = band.position(u);
            let brute = samples
                .iter()
                .map(|s| (p - s.pos).length())
                .fold(f64::INFINITY, f64::min);
            let d = (p - samples[got[u] as usize].pos).length();
            worst = worst.max(d - brute);
            exact += usize::from(d <= brute + 1e-12);
        }
        assert!(
            exact as f64 >= share * band.len() as f64 && worst <= excess,
            "{exact} of {} exact, worst {worst}",
            band.len()
        );
    }
}

#[test]
fn the_distance_to_a_sample_is_continuous_in_the_angle() {
    // A voxel 2 voxels from a sample, its direction swept from along the normal to across it:
    // the tangent plane's distance near the normal, the point's far off it, and no jump in
    // between (a jump makes thin structures' fixed voxels jump between rounds).
    use super::boundary::{sample_distance, PLANE_BLEND};
    let normal = DVec3::new(0.0, 0.0, 1.0);
    let mut last: Option<f64> = None;
    for step in 0..=900 {
        let theta = (step as f64 / 10.0).to_radians();
        let r = 2.0 * DVec3::new(theta.sin(), 0.0, theta.cos());
        let d = sample_distance(r, normal, 1.0);
        let c = theta.cos();
        if c >= PLANE_BLEND[1] {
            assert!((d - 2.0 * c).abs() < 1e-12, "plane at {theta}: {d}");
        }
        if c <= PLANE_BLEND[0] {
            assert!((d - 2.0).abs() < 1e-12, "point at {theta}: {d}");
        }
        if let Some(prev) = last {
            assert!((d - prev).abs() < 0.01, "a jump of {} at {theta}", d - prev);
        }
        last = Some(d);
    }
    // The inside side mirrors it; no normal gives the point's distance.
    let r = DVec3::new(0.3, 0.0, -1.5);
    assert_eq!(
        sample_distance(r, normal, -1.0),
        sample_distance(-r, normal, 1.0)
    );
    assert_eq!(sample_distance(r, DVec3::ZERO, -1.0), r.length());
}

#[test]
fn thin_structures_do_not_depend_on_where_the_rounds_stop() {
    // The bundled atlas's union (thin gyri), solved with the default cap and to convergence:
    // near the surface 0.19 voxel apart. With the tangent plane switched on at one angle and
    // on the ridge voxels too (whose nearest sample flips between a structure's two sides),
    // the fixed voxels jump from round to round and the two fields end 0.82 apart.
    use crate::volume::MaskRule;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/dk_atlas_labels_1mm.nii.gz");
    let atlas = crate::volume::load(&path)
        .expect("atlas")
        .mask(MaskRule::NonZero)
        .expect("mask");
    let m = pad_mask(&atlas, crate::field::PAD);
    let base = SmoothOptions::default();
    let converged = SmoothOptions {
        max_iterations: 1000,
        intermediate_iterations: 1000,
        tolerance: 1e-7,
        intermediate_tolerance: 1e-7,
        ..base
    };
    let (a, _) = smooth_field_report(&m, &base);
    let (b, rb) = smooth_field_report(&m, &converged);
    assert!(
        rb.rounds.iter().all(|r| r.iterations < 1000),
        "not converged"
    );
    let [nx, ny, nz] = m.dims;
    let mut worst: f64 = 0.0;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let (va, vb) = (a.at(i, j, k) as f64, b.at(i, j, k) as f64);
                if va.abs() < 1.5 || vb.abs() < 1.5 {
                    worst = worst.max((va - vb).abs());
                }
            }
        }
    }
    assert!(worst <= 0.3, "{worst} voxel apart");
}

#[test]
fn three_ascending_groups_merge_into_raster_order() {
    use super::stencil::merge_groups;
    let voxel = [2, 9, 11, 1, 5, 12, 0, 3, 4, 10];
    let order = merge_groups(&voxel, [0, 3, 6, 10]);
    let merged: Vec<u32> = order.iter().map(|&u| voxel[u as usize]).collect();
    assert_eq!(merged, [0, 1, 2, 3, 4, 5, 9, 10, 11, 12]);
    assert_eq!(merge_groups(&voxel[..3], [0, 3, 3, 3]), [0, 1, 2]);
    assert!(merge_groups(&[], [0, 0, 0, 0]).is_empty());
}
