//! NRRD, MetaImage and NumPy readers: the shared sphere (`tests/data/analytic_sphere_64.raw`)
//! and anisotropic, rotated spheres written the way 3D Slicer, ITK and `numpy.save` write them
//! (at runtime, in a temporary directory), checked for dims, voxel values and the world
//! position of voxels; then a hostile corpus per reader (truncations, lying sizes, bad
//! dimensions and spacings, unsupported types, gzip/zlib bombs, garbage, and byte mutations of
//! valid headers), each of which must give a one-line error naming the file, or a valid volume,
//! never a panic or a hang.

use flate2::write::{DeflateEncoder, ZlibEncoder};
use flate2::Compression;
use glam::{DMat3, DVec3};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tricast::volume::{load, Volume, Voxels};

mod common;
use common::{expect_err, gzip, root, write};

/// A fresh, empty scratch directory for one test of this file.
fn scratch(name: &str) -> PathBuf {
    common::scratch("volume_formats", name)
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

// =============================================================================================
// NRRD

/// Slicer's segmentation metadata (key:=value pairs), abridged from a `.seg.nrrd`.
const SLICER_KV: &str = "Segment0_Color:=0.501961 0.682353 0.501961
Segment0_ColorAutoGenerated:=1
Segment0_Extent:=21 43 20 43 21 43
Segment0_ID:=Segment_1
Segment0_LabelValue:=1
Segment0_Layer:=0
Segment0_Name:=sphere
Segment0_NameAutoGenerated:=0
Segment0_Tags:=Segmentation.Status:inprogress|TerminologyEntry:Segmentation category and type - 3D Slicer General Anatomy list~SCT^85756007^Tissue~SCT^85756007^Tissue~^^~Anatomic codes - DICOM master list~^^~^^|
Segmentation_ContainedRepresentationNames:=Binary labelmap|Closed surface|
Segmentation_ConversionParameters:=Collapse labelmaps|1|Merge the labelmaps into as few shared labelmaps as possible 1 = created labelmaps will be shared if possible without overwriting each other.&Compute surface normals|1|Compute surface normals. 1 (default) = surface normals are computed. 0 = surface normals are not computed (slightly faster but produces less smooth surface display).&Crop to reference image geometry|0|Crop the model to the extent of reference geometry. 0 (default) = created labelmap will contain the entire model. 1 = created labelmap extent will be within reference image extent.
Segmentation_MasterRepresentation:=Binary labelmap
Segmentation_ReferenceImageExtentOffset:=0 0 0
";

fn vec3(v: DVec3) -> String {
    format!("({},{},{})", v.x, v.y, v.z)
}

/// A `.seg.nrrd` header as 3D Slicer writes it (LPS; data attached after the blank line).
fn slicer_header(g: &Grid, encoding: &str) -> String {
    format!(
        "NRRD0004\n\
         # Complete NRRD file format specification at:\n\
         # http://teem.sourceforge.net/nrrd/format.html\n\
         type: unsigned char\n\
         dimension: 3\n\
         space: left-posterior-superior\n\
         sizes: {} {} {}\n\
         space directions: {} {} {}\n\
         kinds: domain domain domain\n\
         endian: little\n\
         encoding: {encoding}\n\
         space origin: {}\n\
         {SLICER_KV}\n",
        g.dims[0],
        g.dims[1],
        g.dims[2],
        vec3(g.steps[0]),
        vec3(g.steps[1]),
        vec3(g.steps[2]),
        vec3(g.origin),
    )
}

/// Slicer's header for the 64³ sphere with 0.8 x 0.8 x 2 mm voxels.
fn slicer_sphere_grid() -> Grid {
    Grid {
        dims: [N, N, N],
        steps: [
            DVec3::new(0.8, 0.0, 0.0),
            DVec3::new(0.0, 0.8, 0.0),
            DVec3::new(0.0, 0.0, 2.0),
        ],
        origin: DVec3::new(-25.2, -25.2, -64.0),
    }
}

#[test]
fn nrrd_slicer_segmentation_gzip_and_raw() {
    let dir = scratch("nrrd_slicer");
    let s = sphere();
    let g = slicer_sphere_grid();
    for enc in ["gzip", "raw", "gz"] {
        let body = if enc == "raw" { s.clone() } else { gzip(&s) };
        let f = cat(&[slicer_header(&g, enc).as_bytes(), &body]);
        let p = write(&dir, &format!("Segmentation_{enc}.seg.nrrd"), &f);
        let vol = load_ok(&p);
        assert_u8(&vol, [N, N, N], &s);
        assert_eq!(vol.spacing(), [0.8, 0.8, 2.0]);
        // LPS (-25.2, -25.2, -64) -> RAS (25.2, 25.2, -64).
        assert_world(&vol, [0.0, 0.0, 0.0], [25.2, 25.2, -64.0]);
        assert_world(&vol, [10.0, 20.0, 30.0], [17.2, 9.2, -4.0]);
        assert_world(&vol, [63.0, 63.0, 63.0], [-25.2, -25.2, 62.0]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// ITK's NrrdImageIO header for an image with identity direction (17 significant digits).
fn itk_header(sizes: &str, ty: &str, encoding: &str, extra: &str) -> String {
    format!(
        "NRRD0004\n\
         # Complete NRRD file format specification at:\n\
         # http://teem.sourceforge.net/nrrd/format.html\n\
         type: {ty}\n\
         dimension: 3\n\
         space: left-posterior-superior\n\
         sizes: {sizes}\n\
         space directions: (0.80000000000000004,0,0) (0,0.80000000000000004,0) (0,0,2)\n\
         kinds: domain domain domain\n\
         endian: little\n\
         encoding: {encoding}\n\
         space origin: (0,0,0)\n\
         {extra}"
    )
}

#[test]
fn nrrd_itk_attached_and_detached() {
    let dir = scratch("nrrd_itk");
    let s = sphere();
    let check = |vol: &Volume| {
        assert_u8(vol, [N, N, N], &s);
        assert_world(vol, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]);
        assert_world(vol, [1.0, 2.0, 3.0], [-0.8, -1.6, 6.0]);
    };
    let h = itk_header("64 64 64", "unsigned char", "raw", "\n");
    check(&load_ok(&write(&dir, "a.nrrd", &cat(&[h.as_bytes(), &s]))));

    // Detached: ITK writes `data file: NAME.raw.gz` beside the .nhdr.
    write(&dir, "sphere.raw.gz", &gzip(&s));
    let h = itk_header(
        "64 64 64",
        "unsigned char",
        "gzip",
        "data file: sphere.raw.gz\n",
    );
    check(&load_ok(&write(&dir, "sphere.nhdr", h.as_bytes())));
    // Raw, in a subdirectory, with Teem's `datafile:` spelling and `./`; CRLF line ends.
    std::fs::create_dir_all(dir.join("data")).unwrap();
    write(&dir, "data/sphere.raw", &s);
    let h = itk_header("64 64 64", "uchar", "raw", "datafile: ./data/sphere.raw\n")
        .replace('\n', "\r\n");
    check(&load_ok(&write(&dir, "crlf.nhdr", h.as_bytes())));
    // A detached header in a .nrrd file, and one ending with a blank line.
    let h = itk_header("64 64 64", "uint8", "raw", "data file: data/sphere.raw\n\n");
    check(&load_ok(&write(&dir, "detached.nrrd", h.as_bytes())));

    // Missing data file, a directory as data file: the error names header and data file.
    let h = itk_header("64 64 64", "uint8", "raw", "data file: nowhere.raw\n");
    let m = expect_err(&write(&dir, "missing.nhdr", h.as_bytes()), "missing data");
    assert!(
        m.contains("nowhere.raw") && m.contains("cannot open"),
        "{m}"
    );
    let h = itk_header("64 64 64", "uint8", "raw", "data file: data\n");
    expect_err_with(&write(&dir, "dirdata.nhdr", h.as_bytes()), "directory");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The same image as the shipped NIfTI (identity RAS affine), as ITK would write it as NRRD:
/// LPS directions diag(-1, -1, 1). Both must load with the same affine.
#[test]
fn nrrd_and_nifti_of_one_image_agree() {
    let dir = scratch("nrrd_nifti");
    let nii = load_ok(&root().join("tests/data/analytic_sphere_64.nii.gz"));
    let s = sphere();
    let h = "NRRD0004\ntype: unsigned char\ndimension: 3\nspace: left-posterior-superior\n\
             sizes: 64 64 64\nspace directions: (-1,0,0) (0,-1,0) (0,0,1)\n\
             kinds: domain domain domain\nendian: little\nencoding: gzip\n\
             space origin: (-0,-0,0)\n\n";
    let vol = load_ok(&write(&dir, "s.nrrd", &cat(&[h.as_bytes(), &gzip(&s)])));
    assert!(
        vol.affine.abs_diff_eq(nii.affine, 1e-6),
        "{:?} vs {:?}",
        vol.affine,
        nii.affine
    );
    for i in 0..vol.len() {
        assert_eq!(vol.voxels.get(i), nii.voxels.get(i));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nrrd_anisotropic_sphere_renders_round() {
    let dir = scratch("nrrd_round");
    let centre = DVec3::new(10.0, -20.0, 30.0); // LPS
    for (name, rot) in [("axis", DMat3::IDENTITY), ("oblique", oblique())] {
        let g = aniso_grid(rot, centre);
        let v = g.voxelize(centre, 20.0);
        for enc in ["raw", "gzip"] {
            let body = if enc == "raw" { v.clone() } else { gzip(&v) };
            let p = write(
                &dir,
                &format!("{name}_{enc}.seg.nrrd"),
                &cat(&[slicer_header(&g, enc).as_bytes(), &body]),
            );
            let vol = load_ok(&p);
            assert_u8(&vol, g.dims, &v);
            let sp = vol.spacing();
            for (a, b) in sp.iter().zip([0.8, 0.8, 2.0]) {
                assert!((a - b).abs() < 1e-12, "{sp:?}");
            }
            assert_world(&vol, [0.0; 3], ras(g.origin).to_array());
            assert_world(&vol, [5.0, 7.0, 11.0], ras(g.world(5, 7, 11)).to_array());
            assert_round(&vol, ras(centre), 20.0);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Slicer writes a segmentation whose layers are kept separate as 4D, `kinds: list domain
/// domain domain`; one layer is a size-1 leading axis.
#[test]
fn nrrd_4d_with_a_single_layer() {
    let dir = scratch("nrrd_4d");
    let s = sphere();
    let h = "NRRD0004\ntype: unsigned char\ndimension: 4\nspace: left-posterior-superior\n\
             sizes: 1 64 64 64\n\
             space directions: none (0.8,0,0) (0,0.8,0) (0,0,2)\n\
             kinds: list domain domain domain\nencoding: gzip\n\
             space origin: (-25.2,-25.2,-64)\n\n";
    let vol = load_ok(&write(
        &dir,
        "layers.seg.nrrd",
        &cat(&[h.as_bytes(), &gzip(&s)]),
    ));
    assert_u8(&vol, [N, N, N], &s);
    assert_world(&vol, [10.0, 20.0, 30.0], [17.2, 9.2, -4.0]);
    // Trailing size-1 axis, spacings only.
    let h = "NRRD0005\ntype: uchar\ndimension: 4\nsizes: 64 64 64 1\n\
             spacings: 0.5 1 2 nan\nkinds: domain domain domain list\nencoding: raw\n\n";
    let vol = load_ok(&write(&dir, "t.nrrd", &cat(&[h.as_bytes(), &s])));
    assert_u8(&vol, [N, N, N], &s);
    assert_world(&vol, [2.0, 2.0, 2.0], [1.0, 2.0, 4.0]);
    // Three layers: refused.
    let h = "NRRD0004\ntype: unsigned char\ndimension: 4\nspace: left-posterior-superior\n\
             sizes: 3 8 8 8\nspace directions: none (1,0,0) (0,1,0) (0,0,1)\n\
             kinds: list domain domain domain\nencoding: raw\n\n";
    let m = expect_err(
        &write(&dir, "three.nrrd", &cat(&[h.as_bytes(), &[0; 1536]])),
        "3",
    );
    assert!(m.contains("single 3D volume"), "{m}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nrrd_types_and_endianness() {
    let dir = scratch("nrrd_types");
    let types = [
        ("u8", "unsigned char"),
        ("i8", "signed char"),
        ("u16", "unsigned short"),
        ("i16", "short"),
        ("u32", "uint"),
        ("i32", "int"),
        ("i64", "long long"),
        ("f32", "float"),
        ("f64", "double"),
    ];
    for (kind, ty) in types {
        for big in [false, true] {
            for enc in ["raw", "gzip"] {
                let (bytes, vals) = typed_values(kind, big, 12);
                let endian = if big { "big" } else { "little" };
                let h = format!(
                    "NRRD0004\ntype: {ty}\ndimension: 3\nsizes: 3 2 2\nendian: {endian}\n\
                     encoding: {enc}\n\n"
                );
                let body = if enc == "raw" { bytes } else { gzip(&bytes) };
                let p = write(
                    &dir,
                    &format!("{kind}_{endian}_{enc}.nrrd"),
                    &cat(&[h.as_bytes(), &body]),
                );
                let vol = load_ok(&p);
                assert_eq!(vol.dims, [3, 2, 2]);
                assert_values(&vol, kind, &vals);
                assert_eq!(vol.spacing(), [1.0, 1.0, 1.0]);
            }
        }
    }
    // uint32 beyond int32, double beyond float32: refused by the conversion.
    let h = "NRRD0004\ntype: uint32\ndimension: 3\nsizes: 1 1 1\nendian: little\nencoding: raw\n\n";
    let p = write(
        &dir,
        "u32big.nrrd",
        &cat(&[h.as_bytes(), &u32::MAX.to_le_bytes()]),
    );
    expect_err_with(&p, "int32 range");
    let h = "NRRD0004\ntype: double\ndimension: 3\nsizes: 1 1 1\nendian: big\nencoding: raw\n\n";
    let p = write(
        &dir,
        "f64big.nrrd",
        &cat(&[h.as_bytes(), &1e300f64.to_be_bytes()]),
    );
    expect_err_with(&p, "float32 range");
    let h = "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 1 1\nendian: little\nencoding: raw\n\n";
    let p = write(
        &dir,
        "nan.nrrd",
        &cat(&[h.as_bytes(), &1f32.to_le_bytes(), &f32::NAN.to_le_bytes()]),
    );
    expect_err_with(&p, "NaN");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nrrd_spaces_spacings_and_skips() {
    let dir = scratch("nrrd_geom");
    let b = small_ball();
    // RAS as is, LAS flips x; spacings without a space; no geometry at all: unit spacing.
    for (space, want) in [
        ("right-anterior-superior", [11.0, 22.0, 36.0]),
        ("RAS", [11.0, 22.0, 36.0]),
        ("left-anterior-superior", [-11.0, 22.0, 36.0]),
        ("LPS", [-11.0, -22.0, 36.0]),
        ("scanner-xyz", [11.0, 22.0, 36.0]),
        ("3D-right-handed", [11.0, 22.0, 36.0]),
    ] {
        let h = format!(
            "NRRD0004\ntype: uchar\ndimension: 3\nspace: {space}\nsizes: 8 8 8\n\
             space directions: (1,0,0) (0,2,0) (0,0,3)\nspace origin: (10,20,30)\nencoding: raw\n\n"
        );
        let vol = load_ok(&write(&dir, "s.nrrd", &cat(&[h.as_bytes(), &b])));
        assert_u8(&vol, [8, 8, 8], &b);
        assert_world(&vol, [1.0, 1.0, 2.0], want);
    }
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nspace dimension: 3\nsizes: 8 8 8\n\
             space directions: (0,1,0) (-1,0,0) (0,0,1)\nencoding: raw\n\n";
    let vol = load_ok(&write(&dir, "sd.nrrd", &cat(&[h.as_bytes(), &b])));
    assert_world(&vol, [1.0, 2.0, 3.0], [-2.0, 1.0, 3.0]);
    let h =
        "NRRD0001\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nspacings: 0.5 1 2\nencoding: raw\n\n";
    let vol = load_ok(&write(&dir, "sp.nrrd", &cat(&[h.as_bytes(), &b])));
    assert_world(&vol, [2.0, 2.0, 2.0], [1.0, 2.0, 4.0]);
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: raw\n\n";
    let vol = load_ok(&write(&dir, "plain.nrrd", &cat(&[h.as_bytes(), &b])));
    assert_world(&vol, [2.0, 3.0, 4.0], [2.0, 3.0, 4.0]);

    // line skip and byte skip in a detached file; byte skip -1 (data at the end).
    write(
        &dir,
        "skip.raw",
        &cat(&[b"text line\nanother\n", b"XYZ", &b]),
    );
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: raw\n\
             data file: skip.raw\nline skip: 2\nbyte skip: 3\n";
    assert_u8(
        &load_ok(&write(&dir, "skip.nhdr", h.as_bytes())),
        [8, 8, 8],
        &b,
    );
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: raw\n\
             data file: skip.raw\nbyte skip: -1\n";
    assert_u8(
        &load_ok(&write(&dir, "end.nhdr", h.as_bytes())),
        [8, 8, 8],
        &b,
    );
    // gzip: byte skip counts decompressed bytes (as in Teem).
    write(&dir, "skip.raw.gz", &gzip(&cat(&[b"0123456", &b])));
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: gzip\n\
             data file: skip.raw.gz\nbyte skip: 7\n";
    assert_u8(
        &load_ok(&write(&dir, "gzskip.nhdr", h.as_bytes())),
        [8, 8, 8],
        &b,
    );
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: gzip\n\
             data file: skip.raw.gz\nbyte skip: -1\n";
    expect_err_with(&write(&dir, "gzend.nhdr", h.as_bytes()), "byte skip -1");
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: raw\n\
             data file: skip.raw\nline skip: 5\n";
    expect_err_with(&write(&dir, "lines.nhdr", h.as_bytes()), "line skip");
    let _ = std::fs::remove_dir_all(&dir);
}

fn small_nrrd_header(encoding: &str) -> String {
    format!(
        "NRRD0004\n# comment\ntype: unsigned char\ndimension: 3\n\
         space: left-posterior-superior\nsizes: 8 8 8\n\
         space directions: (0.8,0,0) (0,0.8,0) (0,0,2)\nkinds: domain domain domain\n\
         endian: little\nencoding: {encoding}\nspace origin: (-3.2,-3.2,-8)\n\
         Segment0_Name:=ball\n\n"
    )
}

#[test]
fn nrrd_truncated_everywhere() {
    let dir = scratch("nrrd_trunc");
    let b = small_ball();
    for enc in ["raw", "gzip"] {
        let body = if enc == "raw" { b.clone() } else { gzip(&b) };
        let h = small_nrrd_header(enc);
        let f = cat(&[h.as_bytes(), &body]);
        let whole = load_ok(&write(&dir, "whole.nrrd", &f));
        truncations(&dir, &format!("t_{enc}.nrrd"), &f, h.len() + 64, 3, &whole);
    }
    // Detached data truncated.
    let h = "NRRD0004\ntype: short\ndimension: 3\nsizes: 8 8 8\nendian: big\nencoding: raw\ndata file: d.raw\n";
    let p = write(&dir, "d.nhdr", h.as_bytes());
    for len in [0, 1, 511, 1023] {
        write(&dir, "d.raw", &vec![0; len]);
        let m = expect_err_with(&p, "truncated");
        assert!(
            m.contains("d.raw") && m.contains("expected 1024 bytes"),
            "{m}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nrrd_lying_and_bad_headers() {
    let dir = scratch("nrrd_bad");
    let b = small_ball();
    let base = small_nrrd_header("raw");
    let mut n = 0;
    let mut check = |header: String, body: &[u8], want: &str| {
        n += 1;
        let t = Instant::now();
        let p = write(
            &dir,
            &format!("b{n}.nrrd"),
            &cat(&[header.as_bytes(), body]),
        );
        let m = expect_err(&p, want);
        assert!(m.contains(want), "{want}: {m}\n{header}");
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{want}: {:?}",
            t.elapsed()
        );
    };
    let with = |from: &str, to: &str| {
        assert!(base.contains(from), "{from}");
        base.replace(from, to)
    };
    let gz = gzip(&b);
    // Lying sizes: more voxels than data.
    check(with("sizes: 8 8 8", "sizes: 8 8 9"), &b, "truncated");
    check(
        with("sizes: 8 8 8", "sizes: 8 8 9").replace("raw", "gzip"),
        &gz,
        "ends early",
    );
    // Zero, negative, huge, malformed dimensions.
    for (sizes, want) in [
        ("0 8 8", "at least 1"),
        ("8 -1 8", "at least 1"),
        ("8 8", "has 2 values"),
        ("8 8 8 8", "has 4 values"),
        ("8 x 8", "not an integer"),
        ("4294967296 4294967296 4294967296", "too large"),
        (
            "99999999999999999999999999999999999999999 1 1",
            "not an integer",
        ),
        ("2048 2048 2049", "too large"),
        ("65536 65536 65536", "too large"),
    ] {
        check(with("sizes: 8 8 8", &format!("sizes: {sizes}")), &b, want);
    }
    for (d, want) in [
        ("2", "dimension 2"),
        ("5", "dimension 5"),
        ("0", "dimension 0"),
        ("-3", "dimension -3"),
        ("three", "not an integer"),
    ] {
        check(with("dimension: 3", &format!("dimension: {d}")), &b, want);
    }
    // Spacing and geometry.
    let dirs = "space directions: (0.8,0,0) (0,0.8,0) (0,0,2)";
    for (d, want) in [
        (
            "space directions: (0.8,0,0) (0,nan,0) (0,0,2)",
            "not finite",
        ),
        (
            "space directions: (0.8,0,0) (0,inf,0) (0,0,2)",
            "not finite",
        ),
        ("space directions: (0,0,0) (0,0.8,0) (0,0,2)", "singular"),
        ("space directions: (1,0,0) (2,0,0) (0,0,2)", "singular"),
        ("space directions: (0.8,0,0) (0,0.8,0)", "has 2 entries"),
        ("space directions: (0.8,0) (0,0.8,0) (0,0,2)", "components"),
        ("space directions: none (0,0.8,0) (0,0,2)", "none"),
        ("space directions: (0.8,0,0) (0,0.8,0) (0,0,2", "not a list"),
        ("space directions: 0.8 0.8 2", "not a list"),
    ] {
        check(with(dirs, d), &b, want);
    }
    check(
        with("space origin: (-3.2,-3.2,-8)", "space origin: (nan,0,0)"),
        &b,
        "not finite",
    );
    check(
        with("space origin: (-3.2,-3.2,-8)", "space origin: (1,2)"),
        &b,
        "components",
    );
    check(
        with("space: left-posterior-superior\n", ""),
        &b,
        "needs a \"space\"",
    );
    check(
        with("left-posterior-superior", "left-posterior-superior-time"),
        &b,
        "time",
    );
    check(
        with("left-posterior-superior", "up-down-sideways"),
        &b,
        "unknown space",
    );
    let plain = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: raw\n";
    for (sp, want) in [
        ("nan 1 1", "invalid spacing NaN"),
        ("1 0 1", "invalid spacing 0"),
        ("1 1 -2", "invalid spacing -2"),
        ("1 1 inf", "invalid spacing inf"),
        ("1 1", "has 2 values"),
        ("1 a 1", "not a number"),
    ] {
        check(format!("{plain}spacings: {sp}\n\n"), &b, want);
    }
    check(
        format!("{plain}space dimension: 2\n\n"),
        &b,
        "space dimension 2",
    );
    check(
        format!("{plain}kinds: RGB-color domain domain\n\n"),
        &b,
        "RGB-color",
    );
    // Types, encodings, endianness.
    for (ty, want) in [
        ("block", "unsupported type"),
        ("uint64", "uint64"),
        ("unsigned long long", "uint64"),
        ("char", "unsupported type"),
        ("complex", "unsupported type"),
        ("", "unsupported type"),
    ] {
        check(
            with("type: unsigned char", &format!("type: {ty}")),
            &b,
            want,
        );
    }
    for (e, want) in [
        ("bzip2", "unsupported encoding"),
        ("ascii", "unsupported encoding"),
        ("hex", "unsupported encoding"),
        ("zip", "unknown encoding"),
    ] {
        check(with("encoding: raw", &format!("encoding: {e}")), &b, want);
    }
    check(
        with("type: unsigned char", "type: short").replace("endian: little\n", ""),
        &[0; 1024],
        "endian",
    );
    check(
        with("endian: little", "endian: middle"),
        &b,
        "unknown endian",
    );
    // Multi-file data.
    check(
        with("encoding: raw\n", "encoding: raw\ndata file: LIST\n"),
        &[],
        "list of files",
    );
    check(
        with(
            "encoding: raw\n",
            "encoding: raw\ndata file: slice%03d.raw 0 7 1 2\n",
        ),
        &[],
        "numbered files",
    );
    // Garbage and malformed headers.
    check(with("NRRD0004", "NRRD0009"), &b, "NRRD0009");
    check(with("NRRD0004", "NRRD0004x"), &b, "magic");
    check(with("NRRD0004", "nrrd0004"), &b, "not a NRRD file");
    check(with("# comment", "whatever: 3"), &b, "unknown NRRD field");
    check(
        with("# comment", "no colon here"),
        &b,
        "not \"field: value\"",
    );
    check(with("# comment", "sizes: 8 8 8"), &b, "appears twice");
    for field in ["type", "dimension", "sizes", "encoding"] {
        let h: String = base
            .lines()
            .filter(|l| !l.starts_with(&format!("{field}:")))
            .map(|l| format!("{l}\n"))
            .collect();
        check(h, &b, &format!("missing the required field \"{field}\""));
    }
    check(base.trim_end().to_string(), &[], "no voxel data");
    check(String::new(), &[], "empty file");
    check("NRRD0004\n".to_string(), &[], "missing");
    let mut junk = Lcg(7);
    let bytes: Vec<u8> = (0..5000).map(|_| junk.next() as u8).collect();
    check(String::new(), &bytes, "not a NRRD file");
    check("NRRD0004\n".into(), &bytes, "header line");
    // A header that never ends.
    let huge = "# padding padding padding padding padding padding padding padding\n".repeat(80_000);
    check(format!("NRRD0004\n{huge}"), &[], "larger than");
    check(
        format!("NRRD0004\n{}", "x".repeat(5 << 20)),
        &[],
        "larger than",
    );
    // A directory with a NRRD name.
    let sub = dir.join("dir.nrrd");
    std::fs::create_dir_all(&sub).unwrap();
    expect_err_with(&sub, "directory");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A 64³ header over 1 GiB of zeros: only what the header promises is decompressed.
#[test]
fn nrrd_gzip_bomb_is_bounded() {
    let dir = scratch("nrrd_bomb");
    let bomb = gzip_of_deflate(&zeros_deflate(1024));
    let h = "NRRD0004\ntype: unsigned char\ndimension: 3\nsizes: 64 64 64\nencoding: gzip\n\n";
    let p = write(&dir, "bomb.nrrd", &cat(&[h.as_bytes(), &bomb]));
    let t = Instant::now();
    let vol = load_ok(&p);
    assert_eq!(vol.dims, [64, 64, 64]);
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "bomb took {:?}",
        t.elapsed()
    );
    // Behind a huge byte skip: refused before decompressing anything.
    let h = "NRRD0004\ntype: unsigned char\ndimension: 3\nsizes: 64 64 64\nencoding: gzip\n\
             byte skip: 1000000000\n\n";
    let p = write(&dir, "bomb2.nrrd", &cat(&[h.as_bytes(), &bomb[..4096]]));
    expect_err_with(&p, "implausibly large");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nrrd_header_mutations_never_panic() {
    let dir = scratch("nrrd_mut");
    let b = small_ball();
    let t = Instant::now();
    for (i, enc) in ["raw", "gzip"].iter().enumerate() {
        let h = small_nrrd_header(enc);
        let body = if *enc == "raw" { b.clone() } else { gzip(&b) };
        let f = cat(&[h.as_bytes(), &body]);
        let ok = mutations(
            &dir.join("m.nrrd"),
            &f,
            h.len(),
            TEXT_MUTATIONS,
            3000,
            11 + i as u64,
        );
        assert!(ok > 0, "no mutation loaded at all");
    }
    // A detached header over a fixed data file.
    write(&dir, "d.raw", &b);
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nspacings: 1 1 2\n\
             encoding: raw\ndata file: d.raw\nline skip: 0\nbyte skip: 0\n";
    mutations(
        &dir.join("m.nhdr"),
        h.as_bytes(),
        h.len(),
        TEXT_MUTATIONS,
        1000,
        5,
    );
    eprintln!("nrrd mutations: {:?}", t.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

// =============================================================================================
// MetaImage

/// A MetaImage header as ITK's MetaImageIO writes it (keys in ITK's order).
#[allow(clippy::too_many_arguments)]
fn itk_mha_header(
    g: &Grid,
    rot: DMat3,
    spacing: [f64; 3],
    element_type: &str,
    msb: bool,
    compressed: Option<usize>,
    data_file: &str,
) -> String {
    // TransformMatrix: column by column (the direction of index axis 0 first).
    let m: Vec<String> = (0..3)
        .flat_map(|c| rot.col(c).to_array())
        .map(|x| x.to_string())
        .collect();
    let comp = match compressed {
        Some(n) => format!("CompressedData = True\nCompressedDataSize = {n}\n"),
        None => "CompressedData = False\n".into(),
    };
    format!(
        "ObjectType = Image\n\
         NDims = 3\n\
         BinaryData = True\n\
         BinaryDataByteOrderMSB = {}\n\
         {comp}\
         TransformMatrix = {}\n\
         Offset = {} {} {}\n\
         CenterOfRotation = 0 0 0\n\
         AnatomicalOrientation = RAI\n\
         ElementSpacing = {} {} {}\n\
         DimSize = {} {} {}\n\
         ElementType = {element_type}\n\
         ElementDataFile = {data_file}\n",
        if msb { "True" } else { "False" },
        m.join(" "),
        g.origin.x,
        g.origin.y,
        g.origin.z,
        spacing[0],
        spacing[1],
        spacing[2],
        g.dims[0],
        g.dims[1],
        g.dims[2],
    )
}

fn sphere_mha_grid() -> Grid {
    Grid {
        dims: [N, N, N],
        steps: [DVec3::X, DVec3::Y, DVec3::Z],
        origin: DVec3::ZERO,
    }
}

#[test]
fn mha_and_mhd_sphere() {
    let dir = scratch("mha_sphere");
    let s = sphere();
    let g = sphere_mha_grid();
    let check = |vol: &Volume| {
        assert_u8(vol, [N, N, N], &s);
        assert_eq!(vol.spacing(), [1.0, 1.0, 1.0]);
        assert_world(vol, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]);
        assert_world(vol, [1.0, 2.0, 3.0], [-1.0, -2.0, 3.0]); // ITK's LPS -> RAS
    };
    let z = zlib(&s);
    let id = DMat3::IDENTITY;
    let sp = [1.0; 3];
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, Some(z.len()), "LOCAL");
    check(&load_ok(&write(&dir, "c.mha", &cat(&[h.as_bytes(), &z]))));
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, None, "LOCAL");
    check(&load_ok(&write(&dir, "u.mha", &cat(&[h.as_bytes(), &s]))));
    // Without CompressedDataSize (older writers), with CRLF lines.
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, Some(0), "LOCAL")
        .replace("CompressedDataSize = 0\n", "")
        .replace('\n', "\r\n");
    check(&load_ok(&write(
        &dir,
        "crlf.mha",
        &cat(&[h.as_bytes(), &z]),
    )));
    // .mhd + .raw, .mhd + .zraw (ITK names compressed data .zraw), in a subdirectory.
    std::fs::create_dir_all(dir.join("d")).unwrap();
    write(&dir, "d/sphere.raw", &s);
    write(&dir, "d/sphere.zraw", &z);
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, None, "d/sphere.raw");
    check(&load_ok(&write(&dir, "u.mhd", h.as_bytes())));
    let h = itk_mha_header(
        &g,
        id,
        sp,
        "MET_UCHAR",
        false,
        Some(z.len()),
        "d/sphere.zraw",
    );
    check(&load_ok(&write(&dir, "c.mhd", h.as_bytes())));
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, None, "nowhere.raw");
    let m = expect_err(&write(&dir, "missing.mhd", h.as_bytes()), "missing");
    assert!(
        m.contains("nowhere.raw") && m.contains("cannot open"),
        "{m}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_anisotropic_rotated_sphere_renders_round() {
    let dir = scratch("mha_round");
    let centre = DVec3::new(10.0, -20.0, 30.0); // ITK's LPS
    for (name, rot) in [("axis", DMat3::IDENTITY), ("oblique", oblique())] {
        let g = aniso_grid(rot, centre);
        let v = g.voxelize(centre, 20.0);
        let z = zlib(&v);
        let sp = [0.8, 0.8, 2.0];
        for compressed in [false, true] {
            let (h, body) = if compressed {
                (
                    itk_mha_header(&g, rot, sp, "MET_UCHAR", false, Some(z.len()), "LOCAL"),
                    &z,
                )
            } else {
                (
                    itk_mha_header(&g, rot, sp, "MET_UCHAR", false, None, "LOCAL"),
                    &v,
                )
            };
            let p = write(
                &dir,
                &format!("{name}_{compressed}.mha"),
                &cat(&[h.as_bytes(), body]),
            );
            let vol = load_ok(&p);
            assert_u8(&vol, g.dims, &v);
            assert_world(&vol, [0.0; 3], ras(g.origin).to_array());
            assert_world(&vol, [5.0, 7.0, 11.0], ras(g.world(5, 7, 11)).to_array());
            assert_round(&vol, ras(centre), 20.0);
        }
    }
    // TransformMatrix is column-wise: "0 1 0 -1 0 0 0 0 1" sends index axis 0 along LPS +y.
    let b = small_ball();
    let h = "ObjectType = Image\nNDims = 3\nTransformMatrix = 0 1 0 -1 0 0 0 0 1\n\
             Offset = 1 2 3\nElementSpacing = 2 3 4\nDimSize = 8 8 8\n\
             ElementType = MET_UCHAR\nElementDataFile = LOCAL\n";
    let vol = load_ok(&write(&dir, "cols.mha", &cat(&[h.as_bytes(), &b])));
    // LPS: (1,2,3) + 1·2·(0,1,0) + 1·3·(-1,0,0) + 1·4·(0,0,1) = (-2, 4, 7) -> RAS (2, -4, 7).
    assert_world(&vol, [1.0, 1.0, 1.0], [2.0, -4.0, 7.0]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_types_byte_order_and_keys() {
    let dir = scratch("mha_types");
    let g = Grid {
        dims: [3, 2, 2],
        steps: [DVec3::X, DVec3::Y, DVec3::Z],
        origin: DVec3::ZERO,
    };
    for (kind, met) in [
        ("u8", "MET_UCHAR"),
        ("i8", "MET_CHAR"),
        ("u16", "MET_USHORT"),
        ("i16", "MET_SHORT"),
        ("u32", "MET_UINT"),
        ("i32", "MET_INT"),
        ("u32", "MET_ULONG"),
        ("i32", "MET_LONG"),
        ("i64", "MET_LONG_LONG"),
        ("f32", "MET_FLOAT"),
        ("f64", "MET_DOUBLE"),
    ] {
        for msb in [false, true] {
            for compressed in [false, true] {
                let (bytes, vals) = typed_values(kind, msb, 12);
                let body = if compressed { zlib(&bytes) } else { bytes };
                let size = compressed.then_some(body.len());
                let h = itk_mha_header(&g, DMat3::IDENTITY, [1.0; 3], met, msb, size, "LOCAL");
                let p = write(
                    &dir,
                    &format!("{met}_{msb}_{compressed}.mha"),
                    &cat(&[h.as_bytes(), &body]),
                );
                let vol = load_ok(&p);
                assert_eq!(vol.dims, [3, 2, 2]);
                assert_values(&vol, kind, &vals);
            }
        }
    }
    let (bytes, vals) = typed_values("i16", true, 12);
    // ElementByteOrderMSB, ElementSize instead of ElementSpacing, Position instead of Offset,
    // lower-case keys, NDims 4 with a last size of 1.
    let h = "objecttype = image\nNDims = 4\nDimSize = 3 2 2 1\nElementByteOrderMSB = True\n\
             ElementSize = 0.5 1 2 9\nPosition = 1 2 3 0\n\
             TransformMatrix = 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n\
             ElementType = MET_SHORT\nelementdatafile = LOCAL\n";
    let vol = load_ok(&write(&dir, "keys.mha", &cat(&[h.as_bytes(), &bytes])));
    assert_values(&vol, "i16", &vals);
    assert_world(&vol, [2.0, 1.0, 1.0], [-2.0, -3.0, 5.0]);
    // HeaderSize in a separate data file, and -1 (the data are the last bytes).
    write(&dir, "hs.raw", &cat(&[b"0123456789", &bytes]));
    for hs in ["10", "-1"] {
        let h = format!(
            "NDims = 3\nDimSize = 3 2 2\nElementType = MET_SHORT\nBinaryDataByteOrderMSB = True\n\
             HeaderSize = {hs}\nElementDataFile = hs.raw\n"
        );
        let vol = load_ok(&write(&dir, "hs.mhd", h.as_bytes()));
        assert_values(&vol, "i16", &vals);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn small_mha(compressed: bool) -> (String, Vec<u8>) {
    let b = small_ball();
    let body = if compressed { zlib(&b) } else { b };
    let comp = if compressed {
        format!(
            "CompressedData = True\nCompressedDataSize = {}\n",
            body.len()
        )
    } else {
        "CompressedData = False\n".into()
    };
    let h = format!(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
         {comp}TransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = -3.2 -3.2 -8\n\
         CenterOfRotation = 0 0 0\nAnatomicalOrientation = RAI\nElementSpacing = 0.8 0.8 2\n\
         DimSize = 8 8 8\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n"
    );
    (h, body)
}

#[test]
fn mha_truncated_everywhere() {
    let dir = scratch("mha_trunc");
    for compressed in [false, true] {
        let (h, body) = small_mha(compressed);
        let f = cat(&[h.as_bytes(), &body]);
        let whole = load_ok(&write(&dir, "whole.mha", &f));
        truncations(
            &dir,
            &format!("t_{compressed}.mha"),
            &f,
            h.len() + 64,
            3,
            &whole,
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_lying_and_bad_headers() {
    let dir = scratch("mha_bad");
    let (base, body) = small_mha(false);
    let (cbase, cbody) = small_mha(true);
    let mut n = 0;
    let mut check = |header: String, body: &[u8], want: &str| {
        n += 1;
        let t = Instant::now();
        let p = write(&dir, &format!("b{n}.mha"), &cat(&[header.as_bytes(), body]));
        let m = expect_err(&p, want);
        assert!(m.contains(want), "{want}: {m}\n{header}");
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{want}: {:?}",
            t.elapsed()
        );
    };
    let with = |base: &str, from: &str, to: &str| {
        assert!(base.contains(from), "{from}");
        base.replace(from, to)
    };
    // Lying sizes.
    check(
        with(&base, "DimSize = 8 8 8", "DimSize = 8 8 9"),
        &body,
        "truncated",
    );
    check(
        with(&cbase, "DimSize = 8 8 8", "DimSize = 8 8 9"),
        &cbody,
        "ends early",
    );
    let big = format!("CompressedDataSize = {}", cbody.len() + 10);
    check(
        with(
            &cbase,
            &format!("CompressedDataSize = {}", cbody.len()),
            &big,
        ),
        &cbody,
        "truncated",
    );
    check(
        with(
            &cbase,
            &format!("CompressedDataSize = {}", cbody.len()),
            "CompressedDataSize = 10",
        ),
        &cbody,
        "ends early",
    );
    for (d, want) in [
        ("0 8 8", "at least 1"),
        ("8 -8 8", "at least 1"),
        ("8 8", "NDims = 3"),
        ("8 8 8 8", "NDims = 3"),
        ("8 eight 8", "not an integer"),
        ("4294967296 4294967296 4294967296", "too large"),
        ("2048 2048 2049", "too large"),
    ] {
        check(
            with(&base, "DimSize = 8 8 8", &format!("DimSize = {d}")),
            &body,
            want,
        );
    }
    for (nd, want) in [
        ("2", "NDims = 2"),
        ("5", "NDims = 5"),
        ("-1", "NDims = -1"),
        ("x", "not an integer"),
    ] {
        check(
            with(&base, "NDims = 3", &format!("NDims = {nd}")),
            &body,
            want,
        );
    }
    check(
        with(&base, "NDims = 3", "NDims = 4").replace("DimSize = 8 8 8", "DimSize = 8 8 2 4"),
        &body,
        "single 3D volume",
    );
    for (s, want) in [
        ("0.8 nan 2", "non-finite"),
        ("0.8 0 2", "must be > 0"),
        ("0.8 -0.8 2", "must be > 0"),
        ("0.8 0.8", "3 numbers"),
        ("0.8 0.8 inf", "non-finite"),
    ] {
        check(
            with(
                &base,
                "ElementSpacing = 0.8 0.8 2",
                &format!("ElementSpacing = {s}"),
            ),
            &body,
            want,
        );
    }
    let tm = "TransformMatrix = 1 0 0 0 1 0 0 0 1";
    check(
        with(&base, tm, "TransformMatrix = 1 0 0 1 0 0 0 0 1"),
        &body,
        "singular",
    );
    check(
        with(&base, tm, "TransformMatrix = 1 0 0 0 nan 0 0 0 1"),
        &body,
        "non-finite",
    );
    check(
        with(&base, tm, "TransformMatrix = 1 0 0 0 1 0"),
        &body,
        "9 numbers",
    );
    check(
        with(&base, "Offset = -3.2 -3.2 -8", "Offset = 1 2 inf"),
        &body,
        "non-finite",
    );
    for (t, want) in [
        ("MET_ULONG_LONG", "unsupported ElementType"),
        ("MET_UCHAR_ARRAY", "unsupported ElementType"),
        ("MET_STRING", "unsupported ElementType"),
        ("MET_OTHER", "unsupported ElementType"),
        ("", "unsupported ElementType"),
    ] {
        check(
            with(
                &base,
                "ElementType = MET_UCHAR",
                &format!("ElementType = {t}"),
            ),
            &body,
            want,
        );
    }
    check(
        with(&base, "NDims = 3", "NDims = 3\nElementNumberOfChannels = 3"),
        &body,
        "one value per voxel",
    );
    check(
        with(&base, "BinaryData = True", "BinaryData = False"),
        &body,
        "ASCII",
    );
    check(
        with(&base, "BinaryData = True", "BinaryData = Maybe"),
        &body,
        "True or False",
    );
    check(
        with(&base, "ObjectType = Image", "ObjectType = Tube"),
        &body,
        "only images",
    );
    check(
        with(
            &base,
            "BinaryDataByteOrderMSB = False",
            "BinaryDataByteOrderMSB = False\nElementByteOrderMSB = True",
        ),
        &body,
        "disagree",
    );
    check(
        with(&base, "ElementDataFile = LOCAL", "ElementDataFile = LIST"),
        &body,
        "list of files",
    );
    check(
        with(
            &base,
            "ElementDataFile = LOCAL",
            "ElementDataFile = slice%03d.raw 1 8 1",
        ),
        &body,
        "numbered files",
    );
    check(
        with(&base, "ElementDataFile = LOCAL", "ElementDataFile ="),
        &body,
        "empty",
    );
    check(
        with(&base, "NDims = 3", "NDims = 3\nHeaderSize = 12"),
        &body,
        "HeaderSize",
    );
    check(
        with(&base, "NDims = 3", "NDims = 3\nHeaderSize = -2"),
        &body,
        "HeaderSize",
    );
    check(
        with(&cbase, "NDims = 3", "NDims = 3\nHeaderSize = -1"),
        &cbody,
        "HeaderSize = -1",
    );
    check(
        with(&base, "NDims = 3", "NDims = 3\nNDims = 3"),
        &body,
        "appears twice",
    );
    check(with(&base, "NDims = 3", "NDims 3"), &body, "Key = Value");
    for key in ["NDims", "DimSize", "ElementType"] {
        let h: String = base
            .lines()
            .filter(|l| !l.starts_with(&format!("{key} =")))
            .map(|l| format!("{l}\n"))
            .collect();
        check(h, &body, &format!("missing the required key \"{key}\""));
    }
    check(
        with(&base, "ElementDataFile = LOCAL\n", ""),
        &[],
        "ElementDataFile",
    );
    check(String::new(), &[], "empty file");
    let mut junk = Lcg(9);
    let bytes: Vec<u8> = (0..5000).map(|_| junk.next() as u8).collect();
    check(String::new(), &bytes, "not a MetaImage file");
    let mut nan = vec![0u8; 2048];
    nan[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
    check(with(&base, "MET_UCHAR", "MET_FLOAT"), &nan, "NaN");
    check(
        format!(
            "ObjectType = Image\n{}",
            "Comment = padding padding\n".repeat(200_000)
        ),
        &[],
        "larger than",
    );
    let sub = dir.join("dir.mha");
    std::fs::create_dir_all(&sub).unwrap();
    expect_err_with(&sub, "directory");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_zlib_bomb_is_bounded() {
    let dir = scratch("mha_bomb");
    let bomb = zlib_of_deflate(&zeros_deflate(1024));
    let h = "ObjectType = Image\nNDims = 3\nCompressedData = True\nDimSize = 64 64 64\n\
             ElementType = MET_UCHAR\nElementDataFile = LOCAL\n";
    let p = write(&dir, "bomb.mha", &cat(&[h.as_bytes(), &bomb]));
    let t = Instant::now();
    assert_eq!(load_ok(&p).dims, [64, 64, 64]);
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "bomb took {:?}",
        t.elapsed()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_header_mutations_never_panic() {
    let dir = scratch("mha_mut");
    let t = Instant::now();
    for (i, compressed) in [false, true].into_iter().enumerate() {
        let (h, body) = small_mha(compressed);
        let f = cat(&[h.as_bytes(), &body]);
        let ok = mutations(
            &dir.join("m.mha"),
            &f,
            h.len(),
            TEXT_MUTATIONS,
            3000,
            21 + i as u64,
        );
        assert!(ok > 0);
    }
    let b = small_ball();
    write(&dir, "d.raw", &b);
    let h = "NDims = 3\nDimSize = 8 8 8\nElementSpacing = 1 1 2\nHeaderSize = 0\n\
             ElementType = MET_UCHAR\nElementDataFile = d.raw\n";
    mutations(
        &dir.join("m.mhd"),
        h.as_bytes(),
        h.len(),
        TEXT_MUTATIONS,
        1000,
        6,
    );
    eprintln!("mha mutations: {:?}", t.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

// =============================================================================================
// NumPy .npy

/// A `.npy` file as `numpy.save` writes it: magic, version, header length, the dict padded
/// with spaces to a multiple of 64 bytes and ended by a newline, then the data.
fn npy(descr: &str, fortran: bool, shape: &[usize], data: &[u8], version: u8) -> Vec<u8> {
    let shape_s = match shape {
        [a] => format!("({a},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let py_bool = if fortran { "True" } else { "False" };
    let dict = format!("{{'descr': '{descr}', 'fortran_order': {py_bool}, 'shape': {shape_s}, }}");
    npy_raw(&dict, data, version)
}

fn npy_raw(dict: &str, data: &[u8], version: u8) -> Vec<u8> {
    let prefix = if version == 1 { 10 } else { 12 };
    let mut h = dict.as_bytes().to_vec();
    while !(prefix + h.len() + 1).is_multiple_of(64) {
        h.push(b' ');
    }
    h.push(b'\n');
    let mut f = b"\x93NUMPY".to_vec();
    f.extend_from_slice(&[version, 0]);
    if version == 1 {
        f.extend_from_slice(&(h.len() as u16).to_le_bytes());
    } else {
        f.extend_from_slice(&(h.len() as u32).to_le_bytes());
    }
    f.extend_from_slice(&h);
    f.extend_from_slice(data);
    f
}

/// A non-cubic block of the sphere, dims `[40, 48, 56]`, x fastest.
fn sphere_block() -> ([usize; 3], Vec<u8>) {
    let s = sphere();
    let d = [40, 48, 56];
    let mut v = Vec::with_capacity(d[0] * d[1] * d[2]);
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                v.push(s[(i + 10) + N * ((j + 6) + N * (k + 2))]);
            }
        }
    }
    (d, v)
}

#[test]
fn npy_sphere_c_and_fortran_order() {
    let dir = scratch("npy_sphere");
    let s = sphere();
    for version in [1, 2, 3] {
        for (descr, fortran) in [("|u1", false), ("|u1", true), ("<u1", false), ("|b1", true)] {
            let p = write(&dir, "s.npy", &npy(descr, fortran, &[N, N, N], &s, version));
            let vol = load_ok(&p);
            assert_u8(&vol, [N, N, N], &s);
            assert!(vol.affine.abs_diff_eq(glam::DMat4::IDENTITY, 0.0));
        }
    }
    // Non-cubic: C order shape (Z, Y, X) and Fortran order shape (X, Y, Z) are the same bytes
    // and both load as dims [X, Y, Z].
    let (d, v) = sphere_block();
    let c = load_ok(&write(
        &dir,
        "c.npy",
        &npy("|u1", false, &[d[2], d[1], d[0]], &v, 1),
    ));
    assert_u8(&c, d, &v);
    let f = load_ok(&write(
        &dir,
        "f.npy",
        &npy("|u1", true, &[d[0], d[1], d[2]], &v, 1),
    ));
    assert_u8(&f, d, &v);
    // numpy C order: arr[z, y, x], the last index fastest. Voxel (x, y, z) = (3, 5, 7):
    let (x, y, z) = (3usize, 5usize, 7usize);
    let flat_c = (z * d[1] + y) * d[0] + x;
    assert_eq!(c.voxels.get(c.index(x, y, z)), v[flat_c] as f64);
    // A leading size-1 axis (napari's (1, Z, Y, X)), a trailing one in Fortran order, and
    // Python 2's long suffix in the shape.
    let one = load_ok(&write(
        &dir,
        "one.npy",
        &npy("|u1", false, &[1, d[2], d[1], d[0]], &v, 1),
    ));
    assert_u8(&one, d, &v);
    let one = load_ok(&write(
        &dir,
        "onef.npy",
        &npy("|u1", true, &[d[0], d[1], d[2], 1], &v, 2),
    ));
    assert_u8(&one, d, &v);
    let dict = format!(
        "{{'descr': '|u1', 'fortran_order': False, 'shape': ({}L, {}L, {}L), }}",
        d[2], d[1], d[0]
    );
    assert_u8(
        &load_ok(&write(&dir, "py2.npy", &npy_raw(&dict, &v, 1))),
        d,
        &v,
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_dtypes_and_byte_order() {
    let dir = scratch("npy_types");
    for (kind, code) in [
        ("u8", "u1"),
        ("i8", "i1"),
        ("u16", "u2"),
        ("i16", "i2"),
        ("u32", "u4"),
        ("i32", "i4"),
        ("i64", "i8"),
        ("f32", "f4"),
        ("f64", "f8"),
    ] {
        for big in [false, true] {
            let (bytes, vals) = typed_values(kind, big, 24);
            let order = if code.ends_with('1') {
                "|"
            } else if big {
                ">"
            } else {
                "<"
            };
            let descr = format!("{order}{code}");
            // C order (4, 3, 2) -> dims [2, 3, 4].
            let p = write(
                &dir,
                &format!("{kind}_{big}.npy"),
                &npy(&descr, false, &[4, 3, 2], &bytes, 1),
            );
            let vol = load_ok(&p);
            assert_eq!(vol.dims, [2, 3, 4], "{descr}");
            assert_values(&vol, kind, &vals);
        }
    }
    // bool: any non-zero byte is True.
    let vol = load_ok(&write(
        &dir,
        "b.npy",
        &npy("|b1", false, &[1, 1, 4], &[0, 1, 2, 255], 1),
    ));
    assert_values(&vol, "u8", &[0.0, 1.0, 1.0, 1.0]);
    // int64 and uint32 beyond int32, NaN floats: refused.
    let p = write(
        &dir,
        "i8big.npy",
        &npy("<i8", false, &[1, 1, 1], &(1i64 << 40).to_le_bytes(), 1),
    );
    expect_err_with(&p, "int32 range");
    let p = write(
        &dir,
        "u4big.npy",
        &npy(">u4", false, &[1, 1, 1], &u32::MAX.to_be_bytes(), 1),
    );
    expect_err_with(&p, "int32 range");
    let p = write(
        &dir,
        "nan.npy",
        &npy("<f4", false, &[1, 1, 1], &f32::NAN.to_le_bytes(), 1),
    );
    expect_err_with(&p, "NaN");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_sidecar_spacing_and_affine() {
    let dir = scratch("npy_side");
    let centre = DVec3::new(10.0, -20.0, 30.0);
    let g = aniso_grid(DMat3::IDENTITY, centre);
    let v = g.voxelize(centre, 20.0);
    let [x, y, z] = g.dims;
    let p = write(&dir, "ball.npy", &npy("|u1", false, &[z, y, x], &v, 1));
    let vol = load_ok(&p);
    assert_eq!(vol.spacing(), [1.0, 1.0, 1.0]); // no sidecar yet
    write(
        &dir,
        "ball.json",
        br#"{"spacing": [0.8, 0.8, 2.0], "dims": [64, 64, 26]}"#,
    );
    let vol = load_ok(&p);
    assert_u8(&vol, g.dims, &v);
    assert_eq!(vol.spacing(), [0.8, 0.8, 2.0]);
    let o = g.origin;
    let affine = format!(
        r#"{{"affine_voxel_centre_to_world": [[0.8, 0, 0, {}], [0, 0.8, 0, {}], [0, 0, 2, {}], [0, 0, 0, 1]]}}"#,
        o.x, o.y, o.z
    );
    write(&dir, "ball.json", affine.as_bytes());
    let vol = load_ok(&p);
    assert_round(&vol, centre, 20.0);
    for (side, want) in [
        (
            r#"{"spacing": [0.8, 0.8, 2.0], "dims": [26, 64, 64]}"#,
            "does not match",
        ),
        (r#"{"spacing": [0.8, 0, 2.0]}"#, "positive"),
        (r#"{"spacing": [0.8, 2.0]}"#, "3 finite numbers"),
        (
            r#"{"affine_voxel_centre_to_world": [[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#,
            "singular",
        ),
        (r#"{"other": 1}"#, "neither"),
        ("[1, 2]", "object"),
        ("{", "invalid JSON"),
    ] {
        write(&dir, "ball.json", side.as_bytes());
        let m = expect_err_with(&p, want);
        assert!(m.contains("ball.json"), "{m}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_truncated_lying_and_bad() {
    let dir = scratch("npy_bad");
    let b = small_ball();
    let good = npy("|u1", false, &[8, 8, 8], &b, 1);
    let whole = load_ok(&write(&dir, "whole.npy", &good));
    truncations(&dir, "t.npy", &good, 200, 5, &whole);
    let good3 = npy("|u1", true, &[8, 8, 8], &b, 3);
    truncations(&dir, "t3.npy", &good3, 200, 5, &whole);

    let mut n = 0;
    let mut check = |f: Vec<u8>, want: &str| {
        n += 1;
        let t = Instant::now();
        let p = write(&dir, &format!("b{n}.npy"), &f);
        let m = expect_err(&p, want);
        assert!(m.contains(want), "{want}: {m}");
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{want}: {:?}",
            t.elapsed()
        );
    };
    // Lying shapes: data shorter and longer than the shape says.
    check(npy("|u1", false, &[8, 8, 9], &b, 1), "truncated");
    check(npy("|u1", false, &[8, 8, 7], &b, 1), "unexpected bytes");
    check(npy("<u2", false, &[8, 8, 8], &b, 1), "truncated");
    // Bad shapes.
    for (shape, want) in [
        ("(0, 8, 8)", "at least 1"),
        ("(8, -8, 8)", "negative"),
        ("(8, 8)", "2 dimensions"),
        ("(512,)", "1 dimensions"),
        ("()", "0 dimensions"),
        ("(2, 8, 8, 8)", "single 3D volume"),
        ("(8, 8, 8, 1, 1)", "5 dimensions"),
        ("(4294967296, 4294967296, 4294967296)", "too large"),
        ("(2049, 2048, 2048)", "too large"),
        (
            "(99999999999999999999999999999999999999999, 1, 1)",
            "bad integer",
        ),
        ("(8, 8.0, 8)", "expected ','"),
        ("'8 8 8'", "not a tuple"),
    ] {
        let dict = format!("{{'descr': '|u1', 'fortran_order': False, 'shape': {shape}, }}");
        check(npy_raw(&dict, &b, 1), want);
    }
    // Unsupported dtypes.
    for (d, want) in [
        ("<u8", "uint64"),
        ("<f2", "float16"),
        ("<c8", "complex"),
        ("|O", "objects"),
        ("<U10", "unsupported dtype"),
        ("|S3", "unsupported dtype"),
        ("|V4", "unsupported dtype"),
        ("<M8[ns]", "unsupported dtype"),
        ("|u2", "'|'"),
        ("", "unsupported dtype"),
    ] {
        check(npy(d, false, &[8, 8, 8], &b, 1), want);
    }
    check(
        npy_raw(
            "{'descr': [('a', '<u1')], 'fortran_order': False, 'shape': (8, 8, 8), }",
            &b,
            1,
        ),
        "structured",
    );
    // Garbage headers.
    for (dict, want) in [
        ("{'descr': '|u1', 'shape': (8, 8, 8), }", "fortran_order"),
        (
            "{'descr': '|u1', 'fortran_order': 1, 'shape': (8, 8, 8), }",
            "True or False",
        ),
        (
            "{'descr': '|u1', 'fortran_order': False, 'shape': (8, 8, 8), 'x': 0}",
            "unexpected key",
        ),
        (
            "{'descr': '|u1', 'fortran_order': False, 'shape': (8, 8, 8)",
            "expected",
        ),
        (
            "{'descr': '|u1, 'fortran_order': False, 'shape': (8, 8, 8)}",
            "expected",
        ),
        ("['descr', '|u1']", "not a dict"),
        ("", "unexpected character"),
        ("{descr: '|u1'}", "unexpected"),
        (
            "{'descr': '|u1', 'fortran_order': False, 'shape': (8, 8, 8)} junk",
            "after",
        ),
    ] {
        check(npy_raw(dict, &b, 1), want);
    }
    let mut f = good.clone();
    f[6] = 4;
    check(f, "version 4.0");
    let mut f = good.clone();
    f[6] = 0;
    check(f, "version 0.0");
    let mut f = npy("|u1", false, &[8, 8, 8], &b, 2);
    f[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    check(f, "limit");
    let mut f = good.clone();
    f[8..10].copy_from_slice(&60000u16.to_le_bytes());
    check(f, "truncated header");
    let mut f = npy("|u1", false, &[8, 8, 8], &b, 3);
    f[20] = 0xff; // invalid UTF-8 in a version 3 header
    check(f, "UTF-8");
    check(Vec::new(), "empty file");
    check(b"\x93NUM".to_vec(), "truncated header");
    check(b"PK\x03\x04rest of a zip".to_vec(), ".npz");
    let mut junk = Lcg(3);
    check(
        (0..5000).map(|_| junk.next() as u8).collect(),
        "not a NumPy",
    );
    let sub = dir.join("dir.npy");
    std::fs::create_dir_all(&sub).unwrap();
    expect_err_with(&sub, "directory");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_header_mutations_never_panic() {
    let dir = scratch("npy_mut");
    let b = small_ball();
    let t = Instant::now();
    for (i, version) in [1u8, 2, 3].into_iter().enumerate() {
        let f = npy("|u1", i == 1, &[8, 8, 8], &b, version);
        let hlen = f.len() - b.len();
        let ok = mutations(
            &dir.join("m.npy"),
            &f,
            hlen,
            &[
                0x00, b' ', b'\n', b'0', b'9', b'-', b'(', b')', b',', b':', b'\'', b'{', b'}',
                b'L', 0x80, 0xff,
            ],
            2000,
            31 + i as u64,
        );
        assert!(ok > 0);
    }
    let f = npy("<f8", false, &[2, 2, 2], &[0u8; 64], 1);
    mutations(&dir.join("f.npy"), &f, f.len(), &[0x7f, 0xff, 0xf0], 500, 8);
    eprintln!("npy mutations: {:?}", t.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every reader, given every other format's file under its extension, fails cleanly.
#[test]
fn formats_under_the_wrong_name() {
    let dir = scratch("wrong_name");
    let b = small_ball();
    let (mh, mb) = small_mha(true);
    let files: Vec<Vec<u8>> = vec![
        cat(&[small_nrrd_header("gzip").as_bytes(), &gzip(&b)]),
        cat(&[mh.as_bytes(), &mb]),
        npy("|u1", false, &[8, 8, 8], &b, 1),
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
