//! The data files shipped in `tests/data` and `assets` against their JSON sidecars.

use super::*;

#[test]
fn every_data_file_matches_its_sidecar() {
    let files = data_files();
    assert!(
        files.len() >= 6,
        "expected the shipped .nii.gz files, found {files:?}"
    );
    for p in files {
        let side = sidecar_of(&p);
        let vol = load(&p).unwrap_or_else(|e| panic!("{e}"));
        let dims: Vec<usize> = side["dims"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(vol.dims.to_vec(), dims, "{}", p.display());
        assert_eq!(vol.voxels.len(), vol.len());
        let rows = side["affine_voxel_centre_to_world"].as_array().unwrap();
        for (r, row) in rows.iter().enumerate() {
            for (c, want) in row.as_array().unwrap().iter().enumerate() {
                let got = vol.affine.row(r)[c];
                let want = want.as_f64().unwrap();
                assert!(
                    (got - want).abs() < 1e-4,
                    "{}: affine[{r}][{c}] = {got}, sidecar says {want}",
                    p.display()
                );
            }
        }
        let mask = vol
            .mask(MaskRule::NonZero)
            .unwrap_or_else(|e| panic!("{e}"));
        let frac = side["fraction_nonzero"].as_f64().unwrap();
        let expected = frac * vol.len() as f64;
        let got = mask.count_inside() as f64;
        assert!(
            (got - expected).abs() <= 0.5 + 1e-9 * expected,
            "{}: {got} inside, sidecar says {expected}",
            p.display()
        );

        let info = VolumeInfo::of(&vol, MaskRule::NonZero);
        assert_eq!(info.inside, mask.count_inside());
        assert!(info.surface_voxels > 0 && info.surface_voxels < info.inside);
        assert!(info.bbox_index.is_some());
        let text = info.to_string();
        assert!(
            text.contains(&format!("{} x {} x {}", dims[0], dims[1], dims[2])),
            "{text}"
        );
    }
}

#[test]
fn atlas_labels_are_listed() {
    let p = root().join("tests/data/dk_atlas_labels_1mm.nii.gz");
    let vol = load(&p).unwrap_or_else(|e| panic!("{e}"));
    assert!(matches!(vol.voxels, Voxels::U8(_)));
    let info = VolumeInfo::of(&vol, MaskRule::Label(17));
    let labels: Vec<i64> = info.labels().iter().map(|l| l.0).collect();
    assert_eq!(labels, (0..=83).collect::<Vec<i64>>());
    let total: usize = info.labels().iter().map(|l| l.1).sum();
    assert_eq!(total, vol.len());
    let n17 = info.labels().iter().find(|l| l.0 == 17).unwrap().1;
    assert_eq!(info.inside, n17);
    assert_eq!(vol.mask(MaskRule::Label(17)).unwrap().count_inside(), n17);
    assert!(vol.mask(MaskRule::Label(84)).is_err());
}

fn same_masks(a: &Volume, b: &Volume) {
    assert_eq!(a.dims, b.dims);
    assert!(a.affine.abs_diff_eq(b.affine, 1e-6));
    let ma = a.mask(MaskRule::NonZero).unwrap();
    let mb = b.mask(MaskRule::NonZero).unwrap();
    assert!(
        ma.inside == mb.inside,
        "{} and {} differ",
        a.source.display(),
        b.source.display()
    );
}

#[test]
fn nifti_and_raw_give_identical_masks() {
    for stem in ["analytic_sphere_64", "analytic_torus_64"] {
        let d = root().join("tests/data");
        let nii = load(&d.join(format!("{stem}.nii.gz"))).unwrap_or_else(|e| panic!("{e}"));
        let from_json = load(&d.join(format!("{stem}.json"))).unwrap_or_else(|e| panic!("{e}"));
        let from_raw = load(&d.join(format!("{stem}.raw"))).unwrap_or_else(|e| panic!("{e}"));
        same_masks(&nii, &from_json);
        same_masks(&nii, &from_raw);
    }
}

#[test]
fn plain_gzip_and_big_endian_agree() {
    let dir = scratch("variants");
    let le = small_nii();
    let a = load(&write(&dir, "a.nii", &le)).unwrap();
    let b = load(&write(&dir, "b.nii.gz", &gzip(&le))).unwrap();
    // Compression is detected from the content: a plain file named .nii.gz still reads.
    let c = load(&write(&dir, "c.nii.gz", &le)).unwrap();
    // Big-endian copy: swap the header fields we set (all 2- or 4-byte), data is uint8.
    let mut be = le.clone();
    for o in [0usize, 108, 112, 280, 300, 320] {
        be[o..o + 4].reverse();
    }
    for o in (40..56).step_by(2).chain([70, 72, 254]) {
        be[o..o + 2].reverse();
    }
    for o in (76..92).step_by(4) {
        be[o..o + 4].reverse();
    }
    let d = load(&write(&dir, "d.nii", &be)).unwrap();
    for v in [&b, &c, &d] {
        same_masks(&a, v);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
