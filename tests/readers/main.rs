//! The volume readers' tests, one module per format over one shared harness (this file): the
//! shared sphere (`tests/data/analytic_sphere_64.raw`) and anisotropic, rotated spheres written
//! the way 3D Slicer, ITK, `numpy.save` and nibabel write them (at runtime, in a temporary
//! directory), checked for dims, voxel values and the world position of voxels; then a hostile
//! corpus per reader (truncations, lying sizes, bad dimensions and spacings, unsupported types,
//! gzip/zlib bombs, garbage, and byte mutations of valid headers), each of which must give a
//! one-line error naming the file, or a valid volume, never a panic, a hang or a huge
//! allocation. `shipped`: the data files in `tests/data` and `assets` against their sidecars.

use flate2::write::{DeflateEncoder, GzEncoder, ZlibEncoder};
use flate2::Compression;
use glam::{DMat3, DVec3};
use serde_json::{json, Value};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tricast::volume::{load, MaskRule, Volume, VolumeInfo, Voxels};

#[path = "../common/mod.rs"]
mod common;
use common::{expect_err, gzip, root, write};

mod metaimage;
mod nifti;
mod npy;
mod nrrd;
mod nrrd_hostile;
mod raw;
mod shipped;

/// A fresh, empty scratch directory for one test of this suite (names unique across it).
fn scratch(name: &str) -> PathBuf {
    common::scratch("readers", name)
}

const N: usize = 64;

/// Replace the contents of `p` in place. Unlike `fs::write` (which truncates to zero first),
/// this does not make ext4 flush the file to disk on close, which would make the loops below
/// that rewrite one file thousands of times slow on a busy disk.
fn overwrite(p: &Path, bytes: &[u8]) {
    use std::os::unix::fs::FileExt;
    let f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(p)
        .expect("open test file");
    f.write_all_at(bytes, 0).expect("write test file");
    f.set_len(bytes.len() as u64).expect("resize test file");
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut e = ZlibEncoder::new(Vec::new(), Compression::default());
    e.write_all(bytes).expect("zlib");
    e.finish().expect("zlib")
}

fn cat(parts: &[&[u8]]) -> Vec<u8> {
    parts.concat()
}

/// The shared 64³ uint8 sphere, x fastest.
fn sphere() -> Vec<u8> {
    let b = std::fs::read(root().join("tests/data/analytic_sphere_64.raw")).expect("read sphere");
    assert_eq!(b.len(), N * N * N);
    b
}

/// Expect an error containing `want`.
#[track_caller]
fn expect_err_with(path: &Path, want: &str) -> String {
    let msg = expect_err(path, want);
    assert!(msg.contains(want), "expected \"{want}\" in: {msg}");
    msg
}

/// Load, accepting a clean error or a self-consistent volume; never a panic.
#[track_caller]
fn load_cleanly(p: &Path) -> Option<Volume> {
    match load(p) {
        Ok(v) => {
            assert_eq!(v.voxels.len(), v.dims.iter().product::<usize>());
            Some(v)
        }
        Err(e) => {
            let m = e.to_string();
            assert!(m.contains(&p.display().to_string()), "{m}");
            assert!(!m.contains('\n'), "{m}");
            None
        }
    }
}

#[track_caller]
fn load_ok(p: &Path) -> Volume {
    load(p).unwrap_or_else(|e| panic!("{e}"))
}

#[track_caller]
fn assert_u8(vol: &Volume, dims: [usize; 3], want: &[u8]) {
    assert_eq!(vol.dims, dims, "{}", vol.source.display());
    match &vol.voxels {
        Voxels::U8(v) => assert!(v == want, "{}: voxel values differ", vol.source.display()),
        other => panic!("expected uint8, got {}", other.type_name()),
    }
}

/// World position of the centre of voxel `ijk`.
#[track_caller]
fn assert_world(vol: &Volume, ijk: [f64; 3], want: [f64; 3]) {
    let p = vol.affine.transform_point3(DVec3::from_array(ijk));
    assert!(
        p.abs_diff_eq(DVec3::from_array(want), 1e-9),
        "{}: voxel {ijk:?} at {p:?}, want {want:?}",
        vol.source.display()
    );
}

/// LPS -> RAS.
fn ras(p: DVec3) -> DVec3 {
    DVec3::new(-p.x, -p.y, p.z)
}

/// A grid in the writer's (LPS) world: index-axis steps (direction times spacing) and the
/// centre of voxel (0, 0, 0).
struct Grid {
    dims: [usize; 3],
    steps: [DVec3; 3],
    origin: DVec3,
}

impl Grid {
    fn world(&self, i: usize, j: usize, k: usize) -> DVec3 {
        self.origin + self.steps[0] * i as f64 + self.steps[1] * j as f64 + self.steps[2] * k as f64
    }
    /// Voxel centres within `r` of `centre` are 1 (x fastest).
    fn voxelize(&self, centre: DVec3, r: f64) -> Vec<u8> {
        let [a, b, c] = self.dims;
        let mut v = Vec::with_capacity(a * b * c);
        for k in 0..c {
            for j in 0..b {
                for i in 0..a {
                    v.push(u8::from(
                        (self.world(i, j, k) - centre).length_squared() <= r * r,
                    ));
                }
            }
        }
        v
    }
}

/// 0.8 x 0.8 x 2.0 mm voxels, rotated by `rot`, centred on `centre` (LPS).
fn aniso_grid(rot: DMat3, centre: DVec3) -> Grid {
    let dims = [64, 64, 26];
    let s = [0.8, 0.8, 2.0];
    let steps = [0, 1, 2].map(|a| rot.col(a) * s[a]);
    let half = [0, 1, 2].map(|a| (dims[a] - 1) as f64 / 2.0);
    let origin = centre - steps[0] * half[0] - steps[1] * half[1] - steps[2] * half[2];
    Grid {
        dims,
        steps,
        origin,
    }
}

fn oblique() -> DMat3 {
    DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7)
}

/// The loaded volume holds a ball of radius `r` mm around `centre` (RAS world): a voxel is
/// inside exactly when its centre is within `r` (ties excepted), and the ball's world extent is
/// the same along x, y and z (to within a voxel): it renders round.
#[track_caller]
fn assert_round(vol: &Volume, centre: DVec3, r: f64) {
    let [a, b, c] = vol.dims;
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let mut inside = 0usize;
    for k in 0..c {
        for j in 0..b {
            for i in 0..a {
                let p = vol
                    .affine
                    .transform_point3(DVec3::new(i as f64, j as f64, k as f64));
                let d2 = (p - centre).length_squared();
                let is_in = vol.voxels.get(vol.index(i, j, k)) > 0.0;
                if (d2 - r * r).abs() > 1e-6 {
                    assert_eq!(is_in, d2 < r * r, "voxel ({i}, {j}, {k}) at {p:?}");
                }
                if is_in {
                    inside += 1;
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
            }
        }
    }
    let sp = vol.spacing();
    let voxel = sp[0] * sp[1] * sp[2];
    let want = 4.0 / 3.0 * std::f64::consts::PI * r * r * r / voxel;
    assert!(
        (inside as f64 - want).abs() < 0.05 * want,
        "{inside} inside voxels, expected about {want:.0}"
    );
    let ext = hi - lo;
    let max_step = sp.iter().cloned().fold(0.0, f64::max);
    for e in ext.to_array() {
        assert!(
            e <= 2.0 * r + 1e-9 && e >= 2.0 * r - 2.0 * max_step,
            "world extent {ext:?} is not round for radius {r}"
        );
    }
    assert!(((lo + hi) / 2.0 - centre).length() < max_step, "off centre");
}

/// Values `0, 1, .., n-1` mapped into the range of each type, as (element bytes, value read).
fn typed_values(kind: &str, big: bool, n: usize) -> (Vec<u8>, Vec<f64>) {
    let mut bytes = Vec::new();
    let mut vals = Vec::new();
    macro_rules! put {
        ($t:ty, $v:expr) => {{
            let v: $t = $v;
            bytes.extend_from_slice(&if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
            vals.push(v as f64);
        }};
    }
    for i in 0..n {
        let x = i as i64;
        match kind {
            "u8" => put!(u8, (x * 37 % 256) as u8),
            "i8" => put!(i8, (x * 37 % 256 - 128) as i8),
            "u16" => put!(u16, (x * 4099 % 65536) as u16),
            "i16" => put!(i16, (x * 4099 % 65536 - 32768) as i16),
            "u32" => put!(u32, (x * 100_003) as u32),
            "i32" => put!(i32, (x * 100_003 - 600_000) as i32),
            "i64" => put!(i64, x * 100_003 - 600_000),
            "f32" => put!(f32, x as f32 * 0.25 - 1.0),
            "f64" => put!(f64, x as f64 * 0.125 - 1.0),
            _ => unreachable!(),
        }
    }
    (bytes, vals)
}

/// The type a kind is stored as after loading.
fn loaded_type(kind: &str) -> &'static str {
    match kind {
        "u8" => "uint8",
        "i8" | "i16" => "int16",
        "u16" => "uint16",
        "u32" | "i32" | "i64" => "int32",
        _ => "float32",
    }
}

#[track_caller]
fn assert_values(vol: &Volume, kind: &str, vals: &[f64]) {
    assert_eq!(vol.voxels.type_name(), loaded_type(kind), "{kind}");
    assert_eq!(vol.voxels.len(), vals.len());
    for (i, v) in vals.iter().enumerate() {
        assert_eq!(vol.voxels.get(i), *v, "{kind} voxel {i}");
    }
}

/// A deflate stream of `n` MiB of zeros (the body of a gzip or zlib bomb).
fn zeros_deflate(mib: usize) -> Vec<u8> {
    let mut e = DeflateEncoder::new(Vec::new(), Compression::fast());
    let zeros = vec![0u8; 1 << 20];
    for _ in 0..mib {
        e.write_all(&zeros).unwrap();
    }
    e.finish().unwrap()
}

fn gzip_of_deflate(deflate: &[u8]) -> Vec<u8> {
    // A minimal gzip member; the trailer (CRC, size) is never reached by a bounded reader.
    cat(&[&[0x1f, 0x8b, 8, 0, 0, 0, 0, 0, 0, 0xff], deflate, &[0; 8]])
}

fn zlib_of_deflate(deflate: &[u8]) -> Vec<u8> {
    cat(&[&[0x78, 0x01], deflate, &[0; 4]])
}

/// A deterministic pseudo-random generator for the mutation loops.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        self.0 >> 33
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Every byte of `base[..upto]` set to each of `values`, then `random` mutations of 1 to 4
/// random bytes anywhere: each file must load cleanly (a volume or a one-line error naming
/// it). Returns how many loaded.
fn mutations(p: &Path, base: &[u8], upto: usize, values: &[u8], random: usize, seed: u64) -> usize {
    let t = Instant::now();
    let mut ok = 0;
    for o in 0..upto.min(base.len()) {
        for &v in values {
            if base[o] == v {
                continue;
            }
            let mut f = base.to_vec();
            f[o] = v;
            overwrite(p, &f);
            ok += usize::from(load_cleanly(p).is_some());
        }
    }
    let mut rng = Lcg(seed);
    for _ in 0..random {
        let mut f = base.to_vec();
        for _ in 0..1 + rng.below(4) {
            let o = if rng.below(2) == 0 {
                rng.below(upto.min(f.len()))
            } else {
                rng.below(f.len())
            };
            f[o] = rng.next() as u8;
        }
        overwrite(p, &f);
        ok += usize::from(load_cleanly(p).is_some());
    }
    assert!(
        t.elapsed() < Duration::from_secs(60),
        "mutations of {} took {:?}",
        p.display(),
        t.elapsed()
    );
    ok
}

/// Header bytes worth trying at every position of a text header.
const TEXT_MUTATIONS: &[u8] = &[
    0x00, b'\n', b' ', b'0', b'9', b'-', b'(', b')', b',', b':', b'=', b'#', b'.', b'e', 0x80, 0xff,
];

/// Every prefix of `f` (each byte in the first `dense` bytes, then every `step` bytes) must
/// fail cleanly (or, when `ok_if_same`, load the same voxels as the whole file).
fn truncations(dir: &Path, name: &str, f: &[u8], dense: usize, step: usize, whole: &Volume) {
    let t = Instant::now();
    let p = dir.join(name);
    let mut cut = 0;
    while cut < f.len() {
        overwrite(&p, &f[..cut]);
        if let Some(v) = load_cleanly(&p) {
            // Only a cut in a gzip trailer may still give the whole volume.
            assert_eq!(v.dims, whole.dims, "cut at {cut}");
            for i in 0..v.voxels.len() {
                assert_eq!(v.voxels.get(i), whole.voxels.get(i), "cut at {cut}");
            }
            assert!(
                cut + 8 >= f.len(),
                "{name} cut at {cut} of {} loaded",
                f.len()
            );
        }
        cut += if cut < dense { 1 } else { step };
    }
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "truncations took {:?}",
        t.elapsed()
    );
}

/// An 8x8x8 ball (x fastest).
fn small_ball() -> Vec<u8> {
    let mut v = Vec::with_capacity(512);
    for k in 0..8i32 {
        for j in 0..8i32 {
            for i in 0..8i32 {
                v.push(u8::from(
                    (i - 4).pow(2) + (j - 3).pow(2) + (k - 4).pow(2) <= 6,
                ));
            }
        }
    }
    v
}

fn data_files() -> Vec<PathBuf> {
    let mut v = Vec::new();
    for dir in ["tests/data", "assets"] {
        for e in std::fs::read_dir(root().join(dir)).expect("read data dir") {
            let p = e.expect("dir entry").path();
            if p.to_string_lossy().ends_with(".nii.gz") {
                v.push(p);
            }
        }
    }
    v.sort();
    v
}

fn sidecar_of(nii_gz: &Path) -> Value {
    let s = nii_gz.to_string_lossy();
    let json = PathBuf::from(s.trim_end_matches(".nii.gz").to_string() + ".json");
    serde_json::from_str(&std::fs::read_to_string(&json).expect("read sidecar"))
        .expect("parse sidecar")
}

// ---------------------------------------------------------------------------------------------
// A minimal little-endian NIfTI-1 writer for building test files.

fn set_i16(h: &mut [u8], o: usize, v: i16) {
    h[o..o + 2].copy_from_slice(&v.to_le_bytes());
}
fn set_i32(h: &mut [u8], o: usize, v: i32) {
    h[o..o + 4].copy_from_slice(&v.to_le_bytes());
}
fn set_f32(h: &mut [u8], o: usize, v: f32) {
    h[o..o + 4].copy_from_slice(&v.to_le_bytes());
}

/// 352 bytes: header with identity sform, unit pixdim, vox_offset 352, then the 4-byte
/// extension flag (zero).
fn header(dims: [i16; 3], datatype: i16, bitpix: i16) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    set_i32(&mut h, 0, 348);
    set_i16(&mut h, 40, 3);
    for (i, d) in dims.iter().enumerate() {
        set_i16(&mut h, 42 + 2 * i, *d);
    }
    for i in 4..8 {
        set_i16(&mut h, 40 + 2 * i, 1);
    }
    set_i16(&mut h, 70, datatype);
    set_i16(&mut h, 72, bitpix);
    for i in 0..4 {
        set_f32(&mut h, 76 + 4 * i, 1.0);
    }
    set_f32(&mut h, 108, 352.0);
    set_f32(&mut h, 112, 1.0);
    set_i16(&mut h, 254, 1);
    set_f32(&mut h, 280, 1.0);
    set_f32(&mut h, 300, 1.0);
    set_f32(&mut h, 320, 1.0);
    h[344..348].copy_from_slice(b"n+1\0");
    h
}

/// An 8x8x8 uint8 ball, as a complete `.nii` byte string.
fn small_nii() -> Vec<u8> {
    let mut f = header([8, 8, 8], 2, 8);
    for k in 0..8i32 {
        for j in 0..8i32 {
            for i in 0..8i32 {
                let r2 = (i - 4).pow(2) + (j - 4).pow(2) + (k - 4).pow(2);
                f.push(u8::from(r2 <= 6));
            }
        }
    }
    f
}

/// Every reader, given every other format's file under its extension, fails cleanly.
#[test]
fn formats_under_the_wrong_name() {
    let dir = scratch("wrong_name");
    let b = small_ball();
    let (mh, mb) = metaimage::small_mha(true);
    let files: Vec<Vec<u8>> = vec![
        cat(&[
            nrrd_hostile::small_nrrd_header("gzip").as_bytes(),
            &gzip(&b),
        ]),
        cat(&[mh.as_bytes(), &mb]),
        npy::npy("|u1", false, &[8, 8, 8], &b, 1),
        gzip(&b),
    ];
    for (i, f) in files.iter().enumerate() {
        for ext in ["nrrd", "nhdr", "mha", "mhd", "npy"] {
            let p = write(&dir, &format!("f{i}.{ext}"), f);
            load_cleanly(&p);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
