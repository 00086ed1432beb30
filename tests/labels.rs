//! Label maps end to end (CPU backend, so no Vulkan device is needed): `--labels all` and
//! `--labels 3,17` on the 83-label atlas, colours from the default palette and from a colour
//! table, the label channel of the G-buffer, `info --labels`, and the errors.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tricast::volume::default_colour;

const ATLAS: &str = "tests/data/dk_atlas_labels_1mm.nii.gz";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let d = std::env::temp_dir().join(format!("tricast_labels_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("create scratch dir");
        Scratch(d)
    }
    fn path(&self, file: &str) -> String {
        self.0.join(file).to_string_lossy().into_owned()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tricast(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tricast"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run tricast")
}

#[track_caller]
fn expect_one_line_error(out: &Output, contains: &[&str]) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("tricast: error: "), "{err}");
    for c in contains {
        assert!(err.contains(c), "{c:?} missing in {err}");
    }
    err
}

/// The (H, W, 8) G-buffer: per pixel (hit, label).
fn read_gbuffer(path: &str) -> (usize, usize, Vec<(bool, i64)>) {
    let b = std::fs::read(path).expect("read npy");
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = std::str::from_utf8(&b[10..10 + hl]).expect("header");
    let shape = header
        .split_once("'shape': (")
        .and_then(|(_, r)| r.split_once(')'))
        .expect("shape")
        .0;
    let dims: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().expect("dim"))
        .collect();
    assert_eq!(dims.len(), 3);
    assert_eq!(dims[2], 8, "8 channels");
    let f: Vec<f32> = b[10 + hl..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let px = f
        .chunks_exact(8)
        .map(|p| (p[0] == 1.0, p[7] as i64))
        .collect();
    (dims[0], dims[1], px)
}

/// Render the atlas on the CPU with the given extra arguments; per label the pixel colours.
fn render_atlas(s: &Scratch, extra: &[&str]) -> BTreeMap<i64, Vec<[u8; 3]>> {
    let (png, npy) = (s.path("atlas.png"), s.path("atlas.npy"));
    let mut args = vec![
        "render",
        ATLAS,
        "--backend",
        "cpu",
        "--size",
        "160x120",
        "-o",
        &png,
        "--gbuffer",
        &npy,
    ];
    args.extend_from_slice(extra);
    let out = tricast(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = image::open(&png).expect("png").to_rgb8();
    let (h, w, px) = read_gbuffer(&npy);
    assert_eq!((w as u32, h as u32), img.dimensions());
    let mut by_label: BTreeMap<i64, Vec<[u8; 3]>> = BTreeMap::new();
    for (i, &(hit, label)) in px.iter().enumerate() {
        if !hit {
            assert_eq!(label, 0, "a miss has label 0");
            continue;
        }
        let p = img.get_pixel((i % w) as u32, (i / w) as u32).0;
        by_label.entry(label).or_default().push(p);
    }
    by_label
}

/// Per-channel median of a label's pixels, normalised to unit length (shading scales it).
fn chroma(pixels: &[[u8; 3]]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for (ch, o) in c.iter_mut().enumerate() {
        let mut v: Vec<u8> = pixels.iter().map(|p| p[ch]).collect();
        v.sort_unstable();
        *o = v[v.len() / 2] as f64;
    }
    let l = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    [c[0] / l, c[1] / l, c[2] / l]
}

fn unit(c: [f64; 3]) -> [f64; 3] {
    let l = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    [c[0] / l, c[1] / l, c[2] / l]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn all_labels_render_in_their_palette_colours() {
    let s = Scratch::new("all");
    let by_label = render_atlas(&s, &["--labels", "all"]);
    assert!(!by_label.contains_key(&0), "every hit has a selected label");
    let big: Vec<(&i64, &Vec<[u8; 3]>)> = by_label.iter().filter(|(_, p)| p.len() >= 40).collect();
    assert!(big.len() >= 10, "{} labels with ≥ 40 pixels", big.len());
    for (l, px) in &big {
        assert!((1..=83).contains(*l));
        let d = dist(chroma(px), unit(default_colour(**l)));
        assert!(
            d < 0.12,
            "label {l}: colour off its palette entry by {d:.3}"
        );
    }
    // Distinct labels look distinct.
    for (i, (la, pa)) in big.iter().enumerate() {
        for (lb, pb) in &big[i + 1..] {
            let d = dist(chroma(pa), chroma(pb));
            assert!(d > 0.02, "labels {la} and {lb} look alike ({d:.3})");
        }
    }
}

#[test]
fn two_labels_with_a_colour_table() {
    let s = Scratch::new("two");
    let lut = s.path("lut.txt");
    std::fs::write(
        &lut,
        "# FreeSurfer-style LUT\n0 Unknown 0 0 0 0\n3 caudalmiddlefrontal 255 0 0 0\n\
         17 parsopercularis 0 64 255 0\n",
    )
    .expect("lut");
    let by_label = render_atlas(&s, &["--labels", "3,17", "--colors", &lut]);
    let labels: Vec<i64> = by_label.keys().copied().collect();
    assert_eq!(labels, vec![3, 17], "only the two selected labels are hit");
    for (l, want) in [(3, [1.0, 0.0, 0.0]), (17, [0.0, 64.0 / 255.0, 1.0])] {
        let px = &by_label[&l];
        assert!(px.len() > 100, "label {l}: {} pixels", px.len());
        let d = dist(chroma(px), unit(want));
        assert!(d < 0.12, "label {l}: {d:.3} from its table colour");
    }
    // Without a table: the default palette, the same geometry.
    let default = render_atlas(&s, &["--labels", "17,3"]);
    assert_eq!(default[&3].len(), by_label[&3].len());
    assert!(dist(chroma(&default[&17]), unit(default_colour(17))) < 0.12);
    // `--label 17` is `--labels 17`.
    let one = render_atlas(&s, &["--label", "17"]);
    assert_eq!(one.keys().copied().collect::<Vec<_>>(), vec![17]);
}

#[test]
fn info_selection_lines_up_with_the_label_list() {
    let out = tricast(&["info", ATLAS, "--labels", "3,17"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    // The label list gives each label's voxel count; the selection's total is their sum.
    let count = |l: i64| -> usize {
        let key = format!("{l:>5}: ");
        let at = text.find(&key).expect("label listed") + key.len();
        text[at..]
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let line = text
        .lines()
        .find(|l| l.starts_with("selection:"))
        .expect("selection line");
    assert!(line.contains("--labels 3,17: 2 labels (3, 17)"), "{line}");
    assert!(
        line.contains(&format!("{} voxels inside", count(3) + count(17))),
        "{line}"
    );
    let out = tricast(&["info", ATLAS, "--labels", "all"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("84 distinct values (83 nonzero)"), "{text}");
    assert!(
        text.contains("selection:  --labels all: 83 labels (1-83)"),
        "{text}"
    );
}

#[test]
fn label_errors_are_one_line() {
    let s = Scratch::new("errors");
    let png = s.path("never.png");
    let out = tricast(&["render", ATLAS, "--labels", "3,99", "-o", &png]);
    expect_one_line_error(
        &out,
        &[ATLAS, "label 99 is not in the file (present: 1-83)"],
    );
    let out = tricast(&["info", ATLAS, "--labels", "200,201"]);
    expect_one_line_error(&out, &["labels 200-201 are not in the file"]);
    let out = tricast(&["render", ATLAS, "--labels", "3,x", "-o", &png]);
    expect_one_line_error(&out, &["\"x\" is not an integer"]);
    let lut = s.path("bad.txt");
    std::fs::write(&lut, "3 a 255 0 0\n17 b 0 0\n").expect("lut");
    let out = tricast(&[
        "render", ATLAS, "--labels", "all", "--colors", &lut, "-o", &png,
    ]);
    expect_one_line_error(&out, &[&lut, "line 2: 4 words"]);
    std::fs::write(&lut, "3 a 255 0 0\n17 b 0 0 256\n").expect("lut");
    let out = tricast(&[
        "render", ATLAS, "--labels", "all", "--colors", &lut, "-o", &png,
    ]);
    expect_one_line_error(&out, &["line 2: colour component 256 is outside 0..255"]);
    let out = tricast(&["render", ATLAS, "--colors", &lut, "-o", &png]);
    expect_one_line_error(&out, &["--colors needs --labels"]);
    let out = tricast(&[
        "render",
        ATLAS,
        "--labels",
        "all",
        "--threshold",
        "2",
        "-o",
        &png,
    ]);
    expect_one_line_error(&out, &["--threshold"]);
    assert!(!Path::new(&png).exists());
}

/// A 3D Slicer segmentation (`.seg.nrrd`) brings its segment colours (`SegmentN_Color`,
/// `SegmentN_LabelValue`), used when no `--colors` is given.
#[test]
fn slicer_segment_colours_are_used() {
    let s = Scratch::new("seg");
    let n = 24usize;
    let mut header = format!(
        "NRRD0004\ntype: unsigned char\ndimension: 3\nspace: left-posterior-superior\n\
         sizes: {n} {n} {n}\nspace directions: (1,0,0) (0,1,0) (0,0,1)\n\
         kinds: domain domain domain\nencoding: raw\nspace origin: (0,0,0)\n"
    );
    header += "Segment0_Color:=1 0 0\nSegment0_LabelValue:=1\nSegment0_Name:=left\n";
    header += "Segment1_Color:=0.2 0.4 1\nSegment1_LabelValue:=7\nSegment1_Name:=right\n\n";
    let mut bytes = header.into_bytes();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let inside = (5..19).contains(&i) && (5..19).contains(&j) && (5..19).contains(&k);
                bytes.push(if !inside {
                    0
                } else if i < 12 {
                    1
                } else {
                    7
                });
            }
        }
    }
    let seg = s.path("two.seg.nrrd");
    std::fs::write(&seg, bytes).expect("write");
    let (png, npy) = (s.path("seg.png"), s.path("seg.npy"));
    let out = tricast(&[
        "render",
        &seg,
        "--labels",
        "all",
        "--backend",
        "cpu",
        "--size",
        "96x96",
        "-o",
        &png,
        "--gbuffer",
        &npy,
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("colours: the segment colours of the file (2 of 2 labels"),
        "{err}"
    );
    let img = image::open(&png).expect("png").to_rgb8();
    let (_, w, px) = read_gbuffer(&npy);
    let mut by_label: BTreeMap<i64, Vec<[u8; 3]>> = BTreeMap::new();
    for (i, &(hit, l)) in px.iter().enumerate() {
        if hit {
            by_label
                .entry(l)
                .or_default()
                .push(img.get_pixel((i % w) as u32, (i / w) as u32).0);
        }
    }
    assert_eq!(by_label.keys().copied().collect::<Vec<_>>(), vec![1, 7]);
    assert!(dist(chroma(&by_label[&1]), unit([1.0, 0.0, 0.0])) < 0.12);
    assert!(dist(chroma(&by_label[&7]), unit([0.2, 0.4, 1.0])) < 0.12);
    // A bad colour in the header is a clear error.
    let text = std::fs::read(&seg).expect("read");
    let bad = String::from_utf8_lossy(&text).replacen(
        "Segment0_Color:=1 0 0",
        "Segment0_Color:=1 0 9",
        1,
    );
    let bad_path = s.path("bad.seg.nrrd");
    std::fs::write(&bad_path, bad.as_bytes()).ok();
    // (The lossy round trip keeps the header; the voxel bytes are all < 128.)
    let out = tricast(&["render", &bad_path, "--labels", "all", "-o", &png]);
    expect_one_line_error(
        &out,
        &["Segment0_Color:=1 0 9: expected three numbers in 0..1"],
    );
}
