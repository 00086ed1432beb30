use super::*;
use glam::{DMat4, DVec3};

const S2: f64 = std::f64::consts::SQRT_2;

/// The distance in double, to compare with exact values (to its single-precision rounding).
fn wide(g: &[f32]) -> Vec<f64> {
    g.iter().map(|&v| f64::from(v)).collect()
}

#[test]
fn one_inside_voxel() {
    let m = Mask::from_fn([7, 7, 7], DMat4::IDENTITY, |i, j, k| (i, j, k) == (3, 3, 3));
    let g = wide(&signed_distance(&m));
    assert_eq!(g[m.index(3, 3, 3)], -0.5);
    assert_eq!(g[m.index(4, 3, 3)], 0.5);
    assert!((g[m.index(4, 4, 3)] - S2 / 2.0).abs() < 1e-6);
    assert!((g[m.index(4, 4, 4)] - 3f64.sqrt() / 2.0).abs() < 1e-6);
    // Two steps out along x: seed 1/2 at (4,3,3) plus one step of 1.
    assert!((g[m.index(5, 3, 3)] - 1.5).abs() < 1e-6);
    // (5,5,3): from (4,4,3) (√2/2) plus a diagonal step √2.
    assert!((g[m.index(5, 5, 3)] - 1.5 * S2).abs() < 1e-6);
    // (6,4,3): from (4,3,3)? 0.5 + √2 + 1 vs (4,4,3) √2/2 + 2 -> min.
    let want = (0.5 + S2 + 1.0f64).min(S2 / 2.0 + 2.0);
    assert!((g[m.index(6, 4, 3)] - want).abs() < 1e-6);
}

#[test]
fn flat_wall_is_symmetric() {
    // Inside for x < 4: the surface is the plane x = 3.5.
    let m = Mask::from_fn([8, 6, 6], DMat4::IDENTITY, |i, _, _| i < 4);
    let g = wide(&signed_distance(&m));
    for (i, want) in [
        (1, -2.5),
        (2, -1.5),
        (3, -0.5),
        (4, 0.5),
        (5, 1.5),
        (6, 2.5),
    ] {
        assert!((g[m.index(i, 3, 3)] - want).abs() < 1e-6, "x={i}");
    }
}

#[test]
fn block_2x2x2() {
    let m = Mask::from_fn([8, 8, 8], DMat4::IDENTITY, |i, j, k| {
        (3..5).contains(&i) && (3..5).contains(&j) && (3..5).contains(&k)
    });
    let g = wide(&signed_distance(&m));
    // Every block voxel has a 6-adjacent outside voxel.
    assert_eq!(g[m.index(3, 3, 3)], -0.5);
    assert_eq!(g[m.index(4, 4, 4)], -0.5);
    assert_eq!(g[m.index(2, 3, 3)], 0.5); // face neighbour
    assert!((g[m.index(2, 2, 3)] - S2 / 2.0).abs() < 1e-6); // edge
    assert!((g[m.index(2, 2, 2)] - 3f64.sqrt() / 2.0).abs() < 1e-6); // corner
    assert!((g[m.index(1, 3, 3)] - 1.5).abs() < 1e-6);
}

#[test]
fn anisotropic_spacing_uses_physical_steps() {
    // z spacing twice x/y: a wall normal to z has seeds at half the physical step (1.0).
    let aff = DMat4::from_scale(DVec3::new(1.0, 1.0, 2.0));
    let m = Mask::from_fn([5, 5, 8], aff, |_, _, k| k < 4);
    let g = wide(&signed_distance(&m));
    assert!((g[m.index(2, 2, 3)] + 1.0).abs() < 1e-6);
    assert!((g[m.index(2, 2, 4)] - 1.0).abs() < 1e-6);
    assert!((g[m.index(2, 2, 5)] - 3.0).abs() < 1e-6);
    // A wall normal to x keeps unit steps.
    let m = Mask::from_fn([8, 5, 5], aff, |i, _, _| i < 4);
    let g = wide(&signed_distance(&m));
    assert!((g[m.index(4, 2, 2)] - 0.5).abs() < 1e-6);
    assert!((g[m.index(6, 2, 2)] - 2.5).abs() < 1e-6);
}

#[test]
fn wavefront_sweeps_equal_the_sequential_sweeps_bit_for_bit() {
    use crate::progress::testing::Recorder;
    let aff = DMat4::from_scale(DVec3::new(0.8, 1.1, 2.3));
    for dims in [[23, 17, 11], [1, 9, 4], [12, 1, 1], [5, 31, 2]] {
        let m = Mask::from_fn(dims, aff, |i, j, k| {
            let h = (i * 7 + j * 13 + k * 29) % 11;
            h < 3 || (i + 2 * j) % 7 == 0 && k > 0
        });
        let want = sequential_sweeps(&m);
        let rec = Recorder::new(None);
        let got = signed_distance_with(&m, &rec).unwrap();
        for (n, (&a, &b)) in got.iter().zip(&want).enumerate() {
            assert_eq!(a.abs().to_bits(), b.to_bits(), "{dims:?} voxel {n}");
        }
        let st = rec.stages();
        let seeds = 4 * dims[2] as u64;
        assert_eq!(st[0], ("distance seeds".into(), seeds, seeds));
        let fronts = (dims[1] + 2 * dims[2] - 2) as u64;
        assert_eq!(st[1], ("distance sweeps".into(), 2 * fronts, 2 * fronts));
    }
}

#[test]
fn sparse_distance_is_the_whole_grid_distance_clamped() {
    // A tilted torus, a thin plate and a lone voxel, isotropic and anisotropic.
    let shape = |i: usize, j: usize, k: usize| {
        let p = DVec3::new(i as f64, j as f64, k as f64);
        let q = p - DVec3::new(21.3, 19.7, 18.4);
        let (a, b) = (q.x * 0.9 + q.z * 0.43, q.y);
        let ring = ((a * a + b * b).sqrt() - 11.0).hypot(q.z * 0.9 - q.x * 0.43);
        ring < 4.2 || (k == 36 && (4..30).contains(&i)) || (i, j, k) == (40, 3, 3)
    };
    for spacing in [DVec3::ONE, DVec3::new(0.8, 1.0, 2.1)] {
        let m = Mask::from_fn([45, 42, 40], DMat4::from_scale(spacing), shape);
        let dense = signed_distance(&m);
        for cap in [3.0f64, 6.06] {
            let blocks = ActiveBlocks::new(&m, cap.ceil() as usize);
            let boxes = box_counts_sparse(&m, &blocks, &NoProgress).unwrap();
            let sparse = signed_distance_sparse(&m, &blocks, &boxes, cap, &NoProgress)
                .unwrap()
                .to_dense();
            assert!(blocks.count() < blocks.active.len(), "every block active");
            for (v, (&a, &b)) in dense.iter().zip(&sparse).enumerate() {
                let want = a.signum() * a.abs().min(cap as f32);
                assert_eq!(
                    want.to_bits(),
                    b.to_bits(),
                    "voxel {v}: {a} → {b}, cap {cap}"
                );
            }
        }
    }
}

#[test]
fn distance_stops_when_cancelled() {
    use crate::progress::testing::Recorder;
    let m = Mask::from_fn([20, 20, 20], DMat4::IDENTITY, |i, _, _| i < 9);
    let rec = Recorder::new(Some(25));
    assert_eq!(signed_distance_with(&m, &rec), Err(Cancelled));
    // It stopped in the seeds (80 units), soon after the 25th unit.
    let st = rec.stages();
    assert_eq!(st.len(), 1);
    assert!(st[0].2 <= 27, "{st:?}");
    let rec = Recorder::new(Some(85));
    assert_eq!(signed_distance_with(&m, &rec), Err(Cancelled));
    let st = rec.stages();
    assert_eq!(st.len(), 2, "stopped in the sweeps");
    assert!(st[1].2 <= 6, "{st:?}");
}

#[test]
fn sweeps_match_dijkstra() {
    // Irregular shape: compare the two-sweep result with a brute-force Bellman-Ford.
    let m = Mask::from_fn([9, 8, 7], DMat4::IDENTITY, |i, j, k| {
        let h = (i * 7 + j * 13 + k * 29) % 11;
        h < 3 || (i + j) % 5 == 0 && k > 2
    });
    let g = wide(&signed_distance(&m));
    let mut d = wide(&seed_distance(&m));
    let [nx, ny, nz] = m.dims;
    loop {
        let mut changed = false;
        for k in 0..nz as i64 {
            for j in 0..ny as i64 {
                for i in 0..nx as i64 {
                    for dk in -1i64..=1 {
                        for dj in -1i64..=1 {
                            for di in -1i64..=1 {
                                let (a, b, c) = (i + di, j + dj, k + dk);
                                if a < 0
                                    || b < 0
                                    || c < 0
                                    || a >= nx as i64
                                    || b >= ny as i64
                                    || c >= nz as i64
                                {
                                    continue;
                                }
                                let len = ((di * di + dj * dj + dk * dk) as f64).sqrt();
                                let from = d[m.index(a as usize, b as usize, c as usize)] + len;
                                let me = m.index(i as usize, j as usize, k as usize);
                                if from < d[me] - 1e-6 {
                                    d[me] = from;
                                    changed = true;
                                }
                            }
                        }
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    for (n, (&a, &b)) in g.iter().zip(&d).enumerate() {
        assert!((a.abs() - b).abs() < 1e-9, "voxel {n}: {a} vs {b}");
    }
}
