//! A volume made ready to draw, shared by the commands and the Python package: which voxels are
//! inside (a rule, or a selection of labels with their colours), the field preprocessed from
//! them, a renderer holding it (on the GPU the bricks stay on the device from frame to frame),
//! and the camera that frames the mask. Files are the caller's business: a scene starts from a
//! [`Volume`] or a [`Mask`]. Live edits of an editable scene: `edit`.

mod device;
mod edit;
mod mesh;
mod selection;
mod share;
mod translucent;
use device::gpu_renderer;
pub use device::DeviceSummary;
pub use edit::UpdateReport;
use edit::{EditLabels, Editable};
pub use selection::{Selected, Selection};
pub use translucent::{
    no_surface, select_by_opacity, split_by_opacity, LabelOpacity, NoOpaqueSurface, OpacitySplit,
    Translucent,
};

use crate::cpu::composite::composite;
use crate::cpu::CpuRenderer;
use crate::field::edit::VoxelBox;
use crate::field::share::BrickShare;
use crate::field::store::Stored;
use crate::field::{memory, pad_mask, Field, FieldKind, FieldLabels, PAD};
use crate::gpu::{validation_from_env, GpuOptions, WarmingDevice};
use crate::mesh::MeshError;
use crate::progress::{Cancelled, Progress};
use crate::render::{Camera, CameraRequest, Frame, RenderSettings, Renderer};
use crate::volume::{LabelSet, Mask, Volume, VolumeError};
use glam::DVec3;
use std::sync::Arc;

/// Which renderer draws the frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The Vulkan compute renderer (f32).
    Gpu,
    /// The f64 reference renderer on the CPU.
    Cpu,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Gpu => "gpu",
            Backend::Cpu => "cpu",
        }
    }
}

/// How a scene is made: the field and the backend.
#[derive(Debug, Clone)]
pub struct SceneOptions {
    pub kind: FieldKind,
    pub backend: Backend,
    /// Vulkan device: index or name substring (see `tricast devices`); default: the best one.
    pub device: Option<String>,
    /// Device memory (MiB) the bricks may take before they go through a pool (default: half
    /// the device's).
    pub gpu_memory_mib: Option<u64>,
    /// The Khronos validation layer on the GPU (its messages fail the frame).
    pub validation: bool,
    /// Keep the mask and the field for live edits ([`Scene::update_region`]): a byte per
    /// voxel and the field's values more.
    pub editable: bool,
    /// Draw only the cells of this share of the field's bricks, as one of several renderers
    /// whose frames are depth-composited ([`crate::render::nearest_of`]); the frame settings
    /// this allows are in `scene::share`.
    pub share: Option<BrickShare>,
    /// Translucent labels are drawn beside the field (set by [`Scene::from_selected`]): on the
    /// GPU the field's bricks then take at most half the memory budget.
    pub(crate) layers_beside_field: bool,
}

impl SceneOptions {
    /// `kind` on `backend`, the default device; validation as `TRICAST_VALIDATION` says.
    pub fn new(kind: FieldKind, backend: Backend) -> SceneOptions {
        SceneOptions {
            kind,
            backend,
            device: None,
            gpu_memory_mib: None,
            validation: validation_from_env(),
            editable: false,
            share: None,
            layers_beside_field: false,
        }
    }

    /// What the GPU backend opens its device with.
    pub fn gpu_options(&self) -> GpuOptions {
        GpuOptions {
            device: self.device.clone(),
            gpu_memory_mib: self.gpu_memory_mib,
            validation: self.validation,
            layers_beside_field: self.layers_beside_field,
        }
    }
}

/// Why a scene could not be made; the message is one line, as the commands print it.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The volume or the options: an empty mask, an absent label, no surface, bad values.
    #[error("{0}")]
    Input(String),
    /// The preprocessing would need more memory than the machine has.
    #[error("{0}")]
    Memory(String),
    #[error("cancelled")]
    Cancelled,
    /// No Vulkan device, or the device refused the field.
    #[error("{0}")]
    Device(String),
    /// A store that could not be written or read.
    #[error(transparent)]
    Store(#[from] crate::field::store::StoreError),
}

impl From<VolumeError> for SceneError {
    fn from(e: VolumeError) -> Self {
        SceneError::Input(e.to_string())
    }
}

impl From<MeshError> for SceneError {
    fn from(e: MeshError) -> Self {
        match e {
            MeshError::Memory(why) => SceneError::Memory(why),
            MeshError::NoSurface | MeshError::Refused(_) => SceneError::Input(e.to_string()),
            MeshError::Cancelled => SceneError::Cancelled,
        }
    }
}

impl From<Cancelled> for SceneError {
    fn from(_: Cancelled) -> Self {
        SceneError::Cancelled
    }
}

/// A preprocessed field in a renderer, with the world bounds of the mask it came from.
pub struct Scene {
    renderer: Box<dyn Renderer + Send>,
    /// The field drawn, kept on the host (shared with the CPU renderer) for [`Scene::mesh`] and
    /// the edits; `None` when no label is opaque.
    field: Option<Arc<Field>>,
    bounds: (DVec3, DVec3),
    kind: FieldKind,
    labelled: bool,
    /// With labels: the label value and the colour of each palette index.
    palette: Vec<(i64, [f64; 3])>,
    /// `Some` on the GPU backend.
    pub device: Option<DeviceSummary>,
    editable: Option<Editable>,
    /// The share of the bricks it draws, when it draws one.
    share: Option<share::DrawnShare>,
    /// The translucent labels: drawn by the renderer (the GPU) or composited over its frames on
    /// the CPU.
    translucency: Option<translucent::SceneLayers>,
}

impl Scene {
    /// Select the inside of `vol`, check that the preprocessing fits in memory, preprocess and
    /// hand the field to the renderer.
    pub fn from_volume(
        vol: &Volume,
        selection: &Selection,
        opts: &SceneOptions,
        progress: &dyn Progress,
    ) -> Result<Scene, SceneError> {
        let labelled = selection.labels.is_some();
        let item = vol.voxels.item_size();
        memory::check_preprocessing(vol.dims, item, opts.kind, labelled, None)
            .map_err(SceneError::Memory)?;
        let selected = selection.apply(vol)?;
        let surface = memory::surface_voxels(&selected.mask);
        memory::check_preprocessing(vol.dims, item, opts.kind, labelled, Some(surface))
            .map_err(SceneError::Memory)?;
        let mut scene = Scene::from_selected(selected, opts, progress)?;
        if let (Some(LabelSet::List(_)), Some(ed)) = (&selection.labels, scene.editable.as_mut()) {
            // A chosen list of labels: an edit's other values are outside.
            if let Some(l) = ed.labels.as_mut() {
                l.takes_new = false;
            }
        }
        Ok(scene)
    }

    /// Preprocess a mask (with its labels; the mask is dropped once padded) and hand the field
    /// to the renderer. Errors when no surface remains (the gray field removes isolated voxels).
    pub fn from_mask(
        mask: Mask,
        labels: Option<FieldLabels>,
        opts: &SceneOptions,
        progress: &dyn Progress,
    ) -> Result<Scene, SceneError> {
        if opts.editable {
            let padded = pad_mask(&mask, PAD);
            drop(mask);
            let field = Field::from_padded_mask_with(padded.clone(), opts.kind, progress)?;
            let mut scene = Scene::from_field(field, labels.clone(), opts)?;
            scene.editable = Some(Editable {
                padded,
                labels: labels.map(|labels| EditLabels {
                    labels,
                    takes_new: true,
                }),
            });
            return Ok(scene);
        }
        let field = Field::from_owned_mask_with(mask, opts.kind, progress)?;
        Scene::from_field(field, labels, opts)
    }

    /// A scene from a store (`field::store::open`): its own field when `opts.kind` is the
    /// stored one, else its mask preprocessed into `opts.kind`. Editable scenes, and another
    /// kind, need the store opened with its mask; an edit of a stored label map may add labels.
    pub fn from_stored(
        stored: Stored,
        opts: &SceneOptions,
        progress: &dyn Progress,
    ) -> Result<Scene, SceneError> {
        let Stored {
            field,
            mask,
            labels,
            ..
        } = stored;
        if field.kind != opts.kind || opts.editable {
            let Some(mask) = mask else {
                return Err(SceneError::Input(format!(
                    "the store was opened without its mask, which {} needs",
                    if opts.editable {
                        "an editable scene".to_string()
                    } else {
                        format!("the {} field", opts.kind.name())
                    }
                )));
            };
            if field.kind != opts.kind {
                return Scene::from_mask(mask, labels, opts, progress);
            }
            let mut scene = Scene::from_field(field, labels.clone(), opts)?;
            scene.editable = Some(Editable {
                padded: pad_mask(&mask, PAD),
                labels: labels.map(|labels| EditLabels {
                    labels,
                    takes_new: true,
                }),
            });
            return Ok(scene);
        }
        Scene::from_field(field, labels, opts)
    }

    /// A renderer for a field already made.
    pub fn from_field(
        field: Field,
        labels: Option<FieldLabels>,
        opts: &SceneOptions,
    ) -> Result<Scene, SceneError> {
        Scene::from_field_on(field, labels, opts, None)
    }

    /// [`Scene::from_field`] on the GPU backend with a device opened (and a frame's pipelines
    /// compiled) while the field was made ([`crate::gpu::WarmDevice::start`] with
    /// [`SceneOptions::gpu_options`]); `None`, the CPU backend and an editable scene (which
    /// keeps its brick layout) open the device as `from_field` does.
    pub fn from_field_on(
        field: Field,
        labels: Option<FieldLabels>,
        opts: &SceneOptions,
        warm: Option<WarmingDevice>,
    ) -> Result<Scene, SceneError> {
        let Some(bounds) = field.inside_bounds_world() else {
            return Err(SceneError::Input(format!(
                "the mask has no surface left after preprocessing the {} field (only isolated voxels, which the gray field removes; try the binary field or h weight 0)",
                opts.kind.name()
            )));
        };
        if opts.share.is_some() && opts.editable {
            return Err(SceneError::Input(
                "a scene that draws a share of the bricks cannot be edited".into(),
            ));
        }
        let kind = field.kind;
        let labelled = labels.is_some();
        let palette = palette_of(labels.as_ref());
        let share = opts.share.map(|_| share::DrawnShare::new(&field));
        let field = Arc::new(field);
        let (renderer, device): (Box<dyn Renderer + Send>, _) = match opts.backend {
            Backend::Cpu => match &opts.share {
                Some(s) => (
                    Box::new(CpuRenderer::with_share(field.clone(), labels, s)),
                    None,
                ),
                None => (
                    Box::new(CpuRenderer::with_labels(field.clone(), labels)),
                    None,
                ),
            },
            Backend::Gpu => {
                let (r, summary) = gpu_renderer(&field, labels.as_ref(), opts, warm)?;
                (Box::new(r), Some(summary))
            }
        };
        Ok(Scene {
            renderer,
            field: Some(field),
            bounds,
            kind,
            labelled,
            palette,
            device,
            editable: None,
            share,
            translucency: None,
        })
    }

    /// The labels drawn translucent: (label value, opacity), in the order they were selected.
    pub fn translucent_labels(&self) -> Vec<(i64, f64)> {
        self.translucency.as_ref().map_or(Vec::new(), |t| {
            t.translucency
                .layers
                .iter()
                .map(|l| (l.layer.label.value, l.layer.label.opacity))
                .collect()
        })
    }

    /// The field drawn (the opaque labels' with labels); `None` when no label is opaque.
    pub fn field(&self) -> Option<&Field> {
        self.field.as_deref()
    }

    /// World bounds of the voxels inside the mask: (min, max) of their centres.
    pub fn bounds_world(&self) -> (DVec3, DVec3) {
        self.bounds
    }

    pub fn kind(&self) -> FieldKind {
        self.kind
    }

    /// Whether hits are coloured by their labels.
    pub fn labelled(&self) -> bool {
        self.labelled
    }

    /// The selected labels (ascending) and their colours.
    pub fn label_colours(&self) -> Vec<(i64, [f64; 3])> {
        // Ascending by value (a live edit appends the labels it adds).
        let mut c: Vec<(i64, [f64; 3])> = self.palette.iter().skip(1).copied().collect();
        c.sort_by_key(|p| p.0);
        c
    }

    /// New colours for some of the selected labels (the others keep theirs), without
    /// preprocessing or uploading the field again. Errors for a label outside the selection.
    pub fn set_colours_of(&mut self, colours: &[(i64, [f64; 3])]) -> anyhow::Result<()> {
        if !self.labelled {
            anyhow::bail!("the scene was made without labels: there are no label colours to set");
        }
        let mut palette: Vec<[f64; 3]> = self.palette.iter().map(|p| p.1).collect();
        for &(label, rgb) in colours {
            let i = self.palette[1..]
                .iter()
                .position(|p| p.0 == label)
                .ok_or_else(|| anyhow::anyhow!("label {label} is not in the scene's selection"))?;
            palette[i + 1] = rgb;
        }
        self.set_label_colours(&palette)
    }

    /// The camera for `request` framing this scene's mask in an image of `aspect` (w / h).
    pub fn camera(&self, request: &CameraRequest, aspect: f64) -> Result<Camera, String> {
        request.camera(self.bounds, aspect)
    }
}

/// The label value and colour of each palette index.
fn palette_of(labels: Option<&FieldLabels>) -> Vec<(i64, [f64; 3])> {
    labels.map_or(Vec::new(), |l| {
        l.map
            .values
            .iter()
            .copied()
            .zip(l.colours.iter().copied())
            .collect()
    })
}

impl Renderer for Scene {
    fn name(&self) -> String {
        self.renderer.name()
    }
    /// One frame; the field stays where it is (on the device for the GPU).
    fn render(&mut self, settings: &RenderSettings) -> anyhow::Result<Frame> {
        if let Some(why) = self
            .share
            .as_ref()
            .and_then(|s| s.refusal(settings, self.translucency.is_some()))
        {
            anyhow::bail!("{why}");
        }
        let mut frame = self.renderer.render(settings)?;
        if let Some(layers) = self.translucency.as_ref().filter(|l| !l.by_renderer) {
            let t = std::time::Instant::now();
            composite(&mut frame, &layers.translucency, settings);
            frame
                .timings
                .push(("translucent (cpu)", t.elapsed().as_secs_f64() * 1e3));
        }
        Ok(frame)
    }
    fn replace_field(&mut self, field: &Field) -> anyhow::Result<()> {
        self.renderer.replace_field(field)?;
        self.field = Some(Arc::new(field.clone()));
        self.editable = None;
        Ok(())
    }
    /// A field edited elsewhere: the scene's own editable state no longer matches it.
    fn update_field(
        &mut self,
        field: &Field,
        changed: &VoxelBox,
        labels: Option<&FieldLabels>,
    ) -> anyhow::Result<()> {
        self.renderer.update_field(field, changed, labels)?;
        self.field = Some(Arc::new(field.clone()));
        self.editable = None;
        Ok(())
    }
    fn set_label_colours(&mut self, colours: &[[f64; 3]]) -> anyhow::Result<()> {
        self.renderer.set_label_colours(colours)?;
        if let Some(l) = self.editable.as_mut().and_then(|e| e.labels.as_mut()) {
            l.labels.colours = colours.to_vec();
        }
        for (p, &c) in self.palette.iter_mut().zip(colours) {
            p.1 = c;
        }
        for l in self
            .translucency
            .iter_mut()
            .flat_map(|t| t.translucency.layers.iter_mut())
        {
            if let Some(&c) = colours.get(l.layer.label.index as usize) {
                l.layer.label.colour = c;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::NoProgress;
    use crate::volume::{MaskRule, Voxels};
    use glam::DMat4;

    fn ball(n: usize, r: f64) -> Volume {
        let c = (n as f64 - 1.0) / 2.0;
        let mut v = vec![0u8; n * n * n];
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let d = DVec3::new(i as f64 - c, j as f64 - c, k as f64 - c).length();
                    v[i + n * (j + n * k)] = u8::from(d <= r) * 3;
                }
            }
        }
        Volume::from_voxels([n; 3], Voxels::U8(v), DMat4::IDENTITY, "ball".into()).unwrap()
    }

    #[test]
    fn a_scene_frames_and_draws_its_mask() {
        let vol = ball(16, 5.0);
        let opts = SceneOptions::new(FieldKind::default(), Backend::Cpu);
        let mut scene =
            Scene::from_volume(&vol, &Selection::default(), &opts, &NoProgress).unwrap();
        let (lo, hi) = scene.bounds_world();
        // The voxels within 5 of the centre 7.5 run from index 3 to 12 on each axis.
        assert_eq!((lo, hi), (DVec3::splat(3.0), DVec3::splat(12.0)));
        let cam = scene.camera(&CameraRequest::default(), 1.0).unwrap();
        let frame = scene.render(&RenderSettings::new(24, 24, cam)).unwrap();
        assert!(frame.hit_count() > 100, "{}", frame.hit_count());
        assert!(frame.labels.is_empty());
    }

    #[test]
    fn labels_and_errors() {
        let vol = ball(12, 4.0);
        let opts = SceneOptions::new(FieldKind::Binary, Backend::Cpu);
        let sel = Selection {
            labels: Some(LabelSet::List(vec![3])),
            ..Default::default()
        };
        let mut scene = Scene::from_volume(&vol, &sel, &opts, &NoProgress).unwrap();
        assert!(scene.labelled());
        let cam = scene.camera(&CameraRequest::default(), 1.0).unwrap();
        let frame = scene.render(&RenderSettings::new(16, 16, cam)).unwrap();
        assert!(frame.labels.contains(&3));
        // Recolouring: the pixels of label 3 take the new colour, nothing else changes.
        let red = [1.0, 0.0, 0.0];
        scene.set_colours_of(&[(3, red)]).unwrap();
        assert_eq!(scene.label_colours(), vec![(3, red)]);
        let again = scene.render(&RenderSettings::new(16, 16, cam)).unwrap();
        assert_eq!(again.hits, frame.hits);
        for (p, &l) in again.rgba.iter().zip(&again.labels) {
            if l == 3 {
                assert!(p[0] > 0 && p[1] == p[2] && p[1] < p[0], "{p:?}");
            }
        }
        assert!(scene.set_colours_of(&[(4, red)]).is_err());
        assert!(scene.set_colours_of(&[(3, [2.0, 0.0, 0.0])]).is_err());
        let absent = Selection {
            labels: Some(LabelSet::List(vec![7])),
            ..Default::default()
        };
        let e = Scene::from_volume(&vol, &absent, &opts, &NoProgress)
            .err()
            .unwrap();
        assert!(matches!(e, SceneError::Input(_)), "{e}");
        let e = Scene::from_volume(
            &vol,
            &Selection {
                rule: MaskRule::Label(9),
                ..Default::default()
            },
            &opts,
            &NoProgress,
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("empty mask"), "{e}");
    }

    #[test]
    fn a_lone_voxel_has_no_gray_surface() {
        let mut v = vec![0u8; 8 * 8 * 8];
        v[3 + 8 * (3 + 8 * 3)] = 1;
        let vol =
            Volume::from_voxels([8; 3], Voxels::U8(v), DMat4::IDENTITY, "lone".into()).unwrap();
        let opts = SceneOptions::new(FieldKind::default(), Backend::Cpu);
        let e = Scene::from_volume(&vol, &Selection::default(), &opts, &NoProgress)
            .err()
            .unwrap();
        assert!(e.to_string().contains("no surface left"), "{e}");
    }
}
