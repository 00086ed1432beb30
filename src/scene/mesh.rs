//! The surface a scene draws as a triangle mesh (`crate::mesh`): what the Python package's
//! `Scene.mesh()` returns.

use super::{Scene, SceneError};
use crate::mesh::{Mesh, MeshError, MeshOptions, MeshSource};
use crate::progress::Progress;

impl Scene {
    /// What [`Scene::mesh`] meshes: the field drawn, or with translucent labels a field of
    /// every visible label (the field drawn holds the opaque ones only).
    pub fn mesh_source(&self) -> Result<MeshSource, SceneError> {
        if self.share.is_some() {
            // Opened from a store, such a scene reads only its share's part of the field.
            return Err(SceneError::Input(
                "a scene that draws a share of the bricks has only their part of the field: mesh the whole scene".into(),
            ));
        }
        match (&self.translucency, &self.field) {
            (Some(t), _) => Ok(MeshSource::Union {
                map: t.translucency.map.clone(),
                affine: t.translucency.to_map().inverse(),
                kind: self.kind,
            }),
            (None, Some(f)) => Ok(MeshSource::Field(f.clone())),
            (None, None) => Err(MeshError::NoSurface.into()),
        }
    }

    /// A closed mesh of the surface the scene draws, as `tricast mesh` makes it with `opts`
    /// (refined, clipped and capped, simplified), of [`Scene::mesh_source`]. Errors for a scene
    /// that draws a share of the bricks.
    pub fn mesh(&self, opts: &MeshOptions, progress: &dyn Progress) -> Result<Mesh, SceneError> {
        let mut meshes = self.mesh_source()?.meshes(opts, progress)?;
        Ok(meshes.swap_remove(0).mesh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{Field, FieldKind};
    use crate::progress::NoProgress;
    use crate::scene::{Backend, LabelOpacity, SceneOptions, Selection};
    use crate::volume::{LabelSet, Mask, Volume, Voxels};
    use glam::{DMat4, DVec3};

    /// Label 1: a ball of radius 4 about (8, 8, 8); label 2: the slab x ≥ 11 of the ball of
    /// radius 6 beside it, touching label 1.
    fn two_labels() -> Volume {
        let n = 18;
        let mut v = vec![0u8; n * n * n];
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let p = DVec3::new(i as f64, j as f64, k as f64);
                    v[i + n * (j + n * k)] = if (p - DVec3::splat(8.0)).length() <= 4.0 {
                        1
                    } else if i >= 11 && (p - DVec3::new(11.0, 8.0, 8.0)).length() <= 6.0 {
                        2
                    } else {
                        0
                    };
                }
            }
        }
        Volume::from_voxels(
            [n; 3],
            Voxels::U8(v),
            DMat4::from_scale(DVec3::new(1.0, 0.5, 2.0)),
            "two".into(),
        )
        .unwrap()
    }

    fn scene(vol: &Volume, sel: &Selection, kind: FieldKind, editable: bool) -> Scene {
        let opts = SceneOptions {
            editable,
            ..SceneOptions::new(kind, Backend::Cpu)
        };
        Scene::from_volume(vol, sel, &opts, &NoProgress).unwrap()
    }

    fn field_mesh(mask: &Mask, kind: FieldKind) -> Mesh {
        Mesh::from_field_refined(&Field::from_mask(mask, kind), 1)
    }

    #[test]
    fn a_scene_meshes_its_field() {
        let vol = two_labels();
        let kind = FieldKind::default();
        let sel = Selection::default();
        let expected = field_mesh(&sel.apply(&vol).unwrap().mask, kind);
        assert!(
            expected.triangles.len() > 500,
            "{}",
            expected.triangles.len()
        );
        assert_eq!(
            scene(&vol, &sel, kind, false)
                .mesh(&MeshOptions::refined(1), &NoProgress)
                .unwrap(),
            expected
        );
        // Labels 1 and 2 opaque: their union, the same surface.
        let labelled = Selection {
            labels: Some(LabelSet::All),
            ..Default::default()
        };
        assert_eq!(
            scene(&vol, &labelled, kind, false)
                .mesh(&MeshOptions::refined(1), &NoProgress)
                .unwrap(),
            expected
        );
    }

    #[test]
    fn translucent_and_hidden_labels() {
        let vol = two_labels();
        let kind = FieldKind::Binary;
        let only = |values: Vec<i64>| Selection {
            labels: Some(LabelSet::List(values)),
            ..Default::default()
        };
        let opacity = |text: &str| {
            let mut o = LabelOpacity::default();
            o.add(text).unwrap();
            Selection {
                labels: Some(LabelSet::All),
                opacity: o,
                ..Default::default()
            }
        };
        let union = field_mesh(&only(vec![1, 2]).apply(&vol).unwrap().mask, kind);
        let label_1 = field_mesh(&only(vec![1]).apply(&vol).unwrap().mask, kind);
        assert_ne!(union, label_1);
        // The field drawn holds label 1 only; the mesh is of both visible labels.
        let translucent = scene(&vol, &opacity("2=0.3"), kind, false);
        assert_eq!(
            translucent
                .mesh(&MeshOptions::refined(1), &NoProgress)
                .unwrap(),
            union
        );
        assert_eq!(
            scene(&vol, &opacity("1=0.5,2=0.3"), kind, false)
                .mesh(&MeshOptions::refined(1), &NoProgress)
                .unwrap(),
            union
        );
        // A hidden label is left out.
        assert_eq!(
            scene(&vol, &opacity("2=0"), kind, false)
                .mesh(&MeshOptions::refined(1), &NoProgress)
                .unwrap(),
            label_1
        );
        assert_eq!(
            scene(&vol, &opacity("1=0.4,2=0"), kind, false)
                .mesh(&MeshOptions::refined(1), &NoProgress)
                .unwrap(),
            label_1
        );
    }

    #[test]
    fn an_edited_scene_meshes_the_edit() {
        let vol = two_labels();
        let kind = FieldKind::default();
        let sel = Selection::default();
        let mut s = scene(&vol, &sel, kind, true);
        let before = s.mesh(&MeshOptions::refined(0), &NoProgress).unwrap();
        // Fill a 4³ box beside the ball.
        let (origin, size) = ([1, 1, 1], [4, 4, 4]);
        s.update_region(origin, size, &[true; 64], &NoProgress)
            .unwrap();
        let mut mask = sel.apply(&vol).unwrap().mask;
        let n = mask.dims[0];
        for k in 1..5 {
            for j in 1..5 {
                for i in 1..5 {
                    mask.inside[i + n * (j + n * k)] = true;
                }
            }
        }
        let after = s.mesh(&MeshOptions::refined(0), &NoProgress).unwrap();
        assert_ne!(after, before);
        assert_eq!(
            after,
            Mesh::from_field_refined(&Field::from_mask(&mask, kind), 0)
        );
    }
}
