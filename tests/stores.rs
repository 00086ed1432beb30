//! Field stores end to end (issue 13): `tricast preprocess` writes one, and every command that
//! draws opens it to the same pixels, G-buffer and mesh as the volume it was made from; a
//! scene made from a store equals one preprocessed afresh, on both backends (GPU: validation
//! on, ignored when built with `TRICAST_SKIP_GPU=1`), editable included.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tricast::field::store;
use tricast::field::FieldKind;
use tricast::progress::NoProgress;
use tricast::render::{CameraRequest, RenderSettings, Renderer};
use tricast::scene::{Backend, Scene, SceneOptions, Selection};
use tricast::volume::{self, LabelSet};

const ATLAS: &str = "tests/data/dk_atlas_labels_1mm.nii.gz";
const SPHERE: &str = "tests/data/analytic_sphere_64.nii.gz";

fn data(rel: &str) -> String {
    common::root().join(rel).to_string_lossy().into_owned()
}

fn tricast<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tricast"))
        .args(args)
        .current_dir(common::root())
        .output()
        .expect("run tricast")
}

#[track_caller]
fn ok(out: Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "tricast failed: {err}");
    err
}

/// The bytes of the files a command wrote.
fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn arg(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

#[test]
fn a_store_renders_and_meshes_as_the_volume_it_was_made_from() {
    let dir = common::scratch("stores", "commands");
    // A label map (two labels, gray field) and a plain mask (smooth field).
    let cases: [(&str, &[&str]); 2] = [
        (ATLAS, &["--labels", "17,53", "--field", "gray"]),
        (SPHERE, &["--field", "smooth"]),
    ];
    for (n, (file, opts)) in cases.iter().enumerate() {
        let store = dir.join(format!("case{n}.tricast"));
        let mut pre = vec![
            "preprocess".to_string(),
            data(file),
            "-o".into(),
            arg(&store),
        ];
        pre.extend(opts.iter().map(|s| s.to_string()));
        let said = ok(tricast(&pre));
        assert!(said.contains("wrote") && store::is_store(&store), "{said}");
        // The same image and G-buffer from the store (no mask options: it holds them) and
        // from the file.
        let view = ["--backend", "cpu", "--size", "72x56", "--fov", "24"];
        let draw = |input: Vec<String>, tag: &str| -> (Vec<u8>, Vec<u8>) {
            let png = dir.join(format!("{tag}{n}.png"));
            let gb = dir.join(format!("{tag}{n}.npy"));
            let mut a = vec!["render".to_string()];
            a.extend(input);
            a.extend(view.iter().map(|s| s.to_string()));
            a.extend(["-o".into(), arg(&png), "--gbuffer".into(), arg(&gb)]);
            ok(tricast(&a));
            (read(&png), read(&gb))
        };
        let mut from_file = vec![data(file)];
        from_file.extend(opts.iter().map(|s| s.to_string()));
        let a = draw(from_file, "file");
        let b = draw(vec![arg(&store)], "store");
        assert!(a == b, "{file}: the store draws other pixels");
        // A mesh of the store is the file's mesh.
        let (m1, m2) = (dir.join(format!("a{n}.ply")), dir.join(format!("b{n}.ply")));
        let kind = opts[opts.len() - 1];
        let mut mesh_file = vec!["mesh".to_string(), data(file), "-o".into(), arg(&m1)];
        mesh_file.extend(opts.iter().map(|s| s.to_string()));
        ok(tricast(&mesh_file));
        ok(tricast(&[
            "mesh",
            &arg(&store),
            "-o",
            &arg(&m2),
            "--field",
            kind,
        ]));
        assert!(
            read(&m1) == read(&m2),
            "{file}: another mesh from the store"
        );
        let info = tricast(&["info", &arg(&store)]);
        let out = String::from_utf8_lossy(&info.stdout).into_owned();
        assert!(out.contains(&format!("field:      {kind}")), "{out}");
    }
    // Another field than the stored one comes from the stored mask.
    let store = dir.join("case1.tricast");
    let gray = dir.join("gray.png");
    let said = ok(tricast(&[
        "render",
        &arg(&store),
        "--field",
        "gray",
        "--backend",
        "cpu",
        "--size",
        "40x40",
        "-o",
        &arg(&gray),
    ]));
    assert!(said.contains("preprocessing its mask"), "{said}");
    // The bench opens the store instead of preprocessing.
    let out = tricast(&[
        "bench",
        &arg(&store),
        "--backend",
        "cpu",
        "--size",
        "32x32",
        "--frames",
        "1",
        "--mode",
        "full",
    ]);
    let table = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(table.contains("opening the store"), "{table}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn stores_are_refused_with_one_line_and_never_overwritten_unasked() {
    let dir = common::scratch("stores", "refusals");
    let store = dir.join("s.tricast");
    ok(tricast(&[
        "preprocess",
        &data(SPHERE),
        "--field",
        "binary",
        "-o",
        &arg(&store),
    ]));
    let one_line = |out: Output, what: &str| {
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!out.status.success(), "{what}: succeeded");
        assert_eq!(err.lines().count(), 1, "{what}: {err}");
        assert!(
            err.contains(what) && !err.contains("panicked"),
            "{what}: {err}"
        );
    };
    let again = ["preprocess", &data(SPHERE), "-o", &arg(&store)];
    one_line(tricast(&again), "already exists");
    let mut forced = again.to_vec();
    forced.push("--force");
    ok(tricast(&forced));
    let i = store::info(&store).unwrap();
    assert!(matches!(i.kind, FieldKind::Smooth { .. }), "{i:?}");
    // A file in the way is never replaced, even when asked.
    let note = dir.join("note.txt");
    std::fs::write(&note, "mine").unwrap();
    let onto = [
        "preprocess".to_string(),
        data(SPHERE),
        "--force".into(),
        "-o".into(),
        arg(&note),
    ];
    one_line(tricast(&onto), "is not a tricast store");
    assert_eq!(std::fs::read_to_string(&note).unwrap(), "mine");
    // Mask options do not apply to a store.
    one_line(
        tricast(&[
            "render",
            &arg(&store),
            "--labels",
            "1",
            "-o",
            &arg(&dir.join("x.png")),
        ]),
        "is a tricast store",
    );
    // A store larger than the memory there is.
    let mut small = Command::new(env!("CARGO_BIN_EXE_tricast"));
    small
        .args([
            "render",
            &arg(&store),
            "--backend",
            "cpu",
            "-o",
            &arg(&dir.join("x.png")),
        ])
        .env("TRICAST_MEMORY_LIMIT_MB", "0");
    one_line(small.output().unwrap(), "of memory");
    // Another field from the stored mask is checked against the memory as a file is: the
    // brain's binary store opens in 16 MiB, its gray field needs about 32.
    let brain = dir.join("brain.tricast");
    let b = data("tests/data/mni152_brain_mask_1mm.nii.gz");
    ok(tricast(&[
        "preprocess",
        &b,
        "--field",
        "binary",
        "-o",
        &arg(&brain),
    ]));
    let mut again = Command::new(env!("CARGO_BIN_EXE_tricast"));
    again
        .args([
            "render",
            &arg(&brain),
            "--field",
            "gray",
            "--backend",
            "cpu",
        ])
        .args(["-o", &arg(&dir.join("x.png"))])
        .env("TRICAST_MEMORY_LIMIT_MB", "24");
    let out = again.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    // (After the progress lines a render prints: one error line, last.)
    let last = err.lines().last().unwrap_or("");
    assert!(!out.status.success() && !err.contains("panicked"), "{err}");
    assert!(
        last.starts_with("tricast: error:") && last.contains("gray field needs about"),
        "{err}"
    );
    // A store whose chunk is gone.
    std::fs::remove_file(store.join("field/slot/c/0/0/0")).unwrap();
    one_line(
        tricast(&[
            "render",
            &arg(&store),
            "--backend",
            "cpu",
            "-o",
            &arg(&dir.join("x.png")),
        ]),
        "is missing",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_zarr_preprocessed_by_chunks_draws_as_the_whole_zarr() {
    let dir = common::scratch("stores", "chunks");
    let zarr = dir.join("blob.zarr");
    ok(tricast(&["make-blob", "72", "-o", &arg(&zarr)]));
    let store = dir.join("blob.tricast");
    let said = ok(tricast(&[
        "preprocess",
        &arg(&zarr),
        "--field",
        "gray",
        "--chunk",
        "24",
        "-o",
        &arg(&store),
    ]));
    assert!(said.contains("64 chunks"), "{said}");
    let draw = |input: &Path, png: &str| {
        let out = dir.join(png);
        ok(tricast(&[
            "render",
            &arg(input),
            "--field",
            "gray",
            "--backend",
            "cpu",
            "--size",
            "64x64",
            "-o",
            &arg(&out),
        ]));
        read(&out)
    };
    assert!(draw(&zarr, "whole.png") == draw(&store, "chunks.png"));
    // The smooth field and label maps are not chunked: one line each, before any work.
    for extra in [&["--field", "smooth"][..], &["--labels", "all"][..]] {
        let mut a = vec![
            "preprocess".to_string(),
            arg(&zarr),
            "--chunk".into(),
            "24".into(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a.extend(["-o".into(), arg(&dir.join("no.tricast"))]);
        let out = tricast(&a);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!out.status.success() && err.lines().count() == 1, "{err}");
        assert!(!dir.join("no.tricast").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A labelled scene from a store and one preprocessed afresh, through `Scene`, on `backend`;
/// the stored scene editable too.
fn scenes_agree(backend: Backend) {
    let dir = common::scratch("stores", &format!("scene_{backend:?}"));
    let vol = volume::load(&common::root().join(ATLAS)).unwrap();
    let selection = Selection {
        labels: Some(LabelSet::List(vec![17, 53])),
        ..Selection::default()
    };
    let selected = selection.apply(&vol).unwrap();
    let kind = FieldKind::default();
    let field = tricast::field::Field::from_mask(&selected.mask, kind);
    let path: PathBuf = dir.join("atlas.tricast");
    store::write(
        &path,
        &field,
        &selected.mask,
        selected.labels.as_ref(),
        "atlas",
        store::Overwrite::Never,
        &NoProgress,
    )
    .unwrap();
    let mut opts = SceneOptions::new(kind, backend);
    opts.validation = true;
    let mut fresh = Scene::from_volume(&vol, &selection, &opts, &NoProgress).unwrap();
    let cam = fresh.camera(&CameraRequest::default(), 1.0).unwrap();
    let settings = RenderSettings::new(64, 64, cam);
    let want = fresh.render(&settings).unwrap();
    for editable in [false, true] {
        opts.editable = editable;
        let stored = store::open(&path, editable, &NoProgress).unwrap();
        let mut scene = Scene::from_stored(stored, &opts, &NoProgress).unwrap();
        assert_eq!(scene.label_colours(), fresh.label_colours());
        let got = scene.render(&settings).unwrap();
        assert!(
            got.rgba == want.rgba && got.labels == want.labels,
            "{backend:?}, editable {editable}: the stored scene draws other pixels"
        );
    }
    // Without its mask a store cannot give another field.
    let stored = store::open(&path, false, &NoProgress).unwrap();
    opts.kind = FieldKind::Binary;
    opts.editable = false;
    assert!(Scene::from_stored(stored, &opts, &NoProgress).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stored_scene_equals_a_fresh_one_on_the_cpu() {
    scenes_agree(Backend::Cpu);
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn a_stored_scene_equals_a_fresh_one_on_the_gpu() {
    scenes_agree(Backend::Gpu);
}
