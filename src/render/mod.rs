//! What both renderer backends share: the camera, the settings, the per-pixel hit buffer, the
//! shading formula and the image / G-buffer outputs.

mod animation;
mod camera;
mod clip;
mod depth_composite;
mod output;
mod shading;

pub use animation::{AnimationOutput, AnimationWriter, FramePattern, DEFAULT_FPS};
pub use camera::{Camera, CameraRequest, BUNNY_VIEW, DEFAULT_UP, DEFAULT_VIEW};
pub use clip::{
    cap_plane, cap_tolerance, clip_interval, ClipPlane, IndexPlane, CAP_DEPTH, CAP_TOLERANCE,
    MAX_CLIP_PLANES,
};
pub use depth_composite::nearest_of;
pub use output::{
    gbuffer_npy_bytes, png_bytes, write_atomic, write_gbuffer_npy, write_png, GBUFFER_CHANNELS,
};
pub use shading::{background, shade, Shading};

use glam::DVec3;

/// Which interpolant the surface is the zero set of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Filter {
    Tricubic,
    Trilinear,
}

/// How pixels are cast (SPEC §4–5, the paper's Table 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Constant-step sampling along the ray (the baseline).
    Step,
    /// Every pixel cast with the case analysis and root finding.
    Full,
    /// Every other pixel (checkerboard) cast, the rest interpolated in object space.
    HitInterp,
    /// As `hit-interp`, and pixels on suspected silhouettes are cast.
    HitInterpEdges,
    /// One ray per 3×3 block, image-space cubic interpolation, silhouettes re-cast.
    Coarse3,
}

/// How the shading normal is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum NormalMethod {
    /// From neighbouring pixels' hit points (the paper).
    Image,
    /// The analytic gradient of the interpolant at the hit point.
    Gradient,
}

impl Filter {
    pub fn name(self) -> &'static str {
        match self {
            Filter::Tricubic => "tricubic",
            Filter::Trilinear => "trilinear",
        }
    }
}

impl Mode {
    pub const ALL: [Mode; 5] = [
        Mode::Step,
        Mode::Full,
        Mode::HitInterp,
        Mode::HitInterpEdges,
        Mode::Coarse3,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Mode::Step => "step",
            Mode::Full => "full",
            Mode::HitInterp => "hit-interp",
            Mode::HitInterpEdges => "hit-interp-edges",
            Mode::Coarse3 => "coarse3",
        }
    }
}

impl NormalMethod {
    pub fn name(self) -> &'static str {
        match self {
            NormalMethod::Image => "image",
            NormalMethod::Gradient => "gradient",
        }
    }
}

/// Two hit points `k` pixels apart belong to one surface when they are closer than
/// `EDGE_FACTOR · k` pixel footprints (admits surfaces up to ≈ 75° from facing the eye): the
/// rule of both backends' pass 2.
pub const EDGE_FACTOR: f64 = 4.0;

/// Everything that decides a frame besides the field.
#[derive(Debug, Clone)]
pub struct RenderSettings {
    pub width: usize,
    pub height: usize,
    pub camera: Camera,
    pub filter: Filter,
    pub mode: Mode,
    pub normals: NormalMethod,
    pub shading: Shading,
    /// Sample spacing of [`Mode::Step`], in voxels.
    pub step_size: f64,
    /// Clipping planes (at most [`MAX_CLIP_PLANES`]): what they remove is not drawn, and where
    /// they cut the inside the cut face is (a cap).
    pub clip: Vec<ClipPlane>,
    /// Draw only the image rows `start..end` (`None`: all); the other pixels are left empty
    /// (no hit, the background colour). A pixel of those rows is the whole frame's, except
    /// within [`ROWS_HALO`] rows of their ends, where the interpolating modes and image-space
    /// normals read neighbours that were not drawn: a frame drawn in bands of rows (one per
    /// worker: `tricast.dask.render`) draws each band with that halo and keeps the band.
    pub rows: Option<(usize, usize)>,
}

/// Rows beyond a band that a frame drawn in bands draws and drops (see
/// [`RenderSettings::rows`]): the coarse mode's fill reads cast pixels up to 3 rows away, the
/// edge test and image normals 1–2 more.
pub const ROWS_HALO: usize = 8;

impl RenderSettings {
    pub fn new(width: usize, height: usize, camera: Camera) -> Self {
        RenderSettings {
            width,
            height,
            camera,
            filter: Filter::Tricubic,
            mode: Mode::Full,
            normals: NormalMethod::Gradient,
            shading: Shading::default(),
            step_size: 0.05,
            clip: Vec::new(),
            rows: None,
        }
    }

    /// The pixels (x0, y0, x1, y1, exclusive) to draw: [`RenderSettings::rows`] of the image,
    /// clamped to it, or the whole image.
    pub fn drawn_rect(&self) -> [usize; 4] {
        let (y0, y1) = self.rows.unwrap_or((0, self.height));
        let y1 = y1.min(self.height);
        [0, y0.min(y1), self.width, y1]
    }
}

/// A ray-surface intersection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the eye along the unit world-space ray.
    pub t: f64,
    /// World position.
    pub point: DVec3,
}

/// Counters for the benchmark table.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RenderStats {
    pub rays_cast: u64,
    pub evaluations: u64,
    pub candidate_cells: u64,
    /// Tiles the frame was drawn in when its bricks go through a device pool (0: every brick
    /// resident), and the bricks copied into the pool for it.
    pub pool_tiles: u64,
    pub bricks_streamed: u64,
}

impl std::ops::AddAssign for RenderStats {
    fn add_assign(&mut self, o: Self) {
        self.rays_cast += o.rays_cast;
        self.evaluations += o.evaluations;
        self.candidate_cells += o.candidate_cells;
        self.pool_tiles += o.pool_tiles;
        self.bricks_streamed += o.bricks_streamed;
    }
}

/// A rendered frame: per pixel hit and unit world normal (outward), and the shaded colours.
/// Row 0 is the top of the image.
#[derive(Debug, Clone)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub hits: Vec<Option<Hit>>,
    pub normals: Vec<DVec3>,
    pub rgba: Vec<[u8; 4]>,
    /// Per pixel the label value of the hit (0 for a miss) when the frame was rendered with
    /// labels; empty otherwise.
    pub labels: Vec<i64>,
    pub stats: RenderStats,
    /// Time of each pass in milliseconds, as measured by the backend (GPU timestamps on the GPU).
    pub timings: Vec<(&'static str, f64)>,
}

impl Frame {
    /// A frame of background only, no hits (`labelled`: with the label of every pixel, 0).
    pub fn background(s: &RenderSettings, labelled: bool) -> Frame {
        let n = s.width * s.height;
        Frame {
            width: s.width,
            height: s.height,
            hits: vec![None; n],
            normals: vec![glam::DVec3::ZERO; n],
            rgba: vec![background(&s.shading); n],
            labels: if labelled { vec![0; n] } else { Vec::new() },
            stats: RenderStats::default(),
            timings: Vec::new(),
        }
    }
}

/// A backend that draws frames of one preprocessed field: the CPU reference or the GPU.
pub trait Renderer {
    /// What draws the image, e.g. "cpu reference" or the GPU's device name.
    fn name(&self) -> String;
    fn render(&mut self, settings: &RenderSettings) -> anyhow::Result<Frame>;
    /// Replace the colour of every palette index of the labels (as `FieldLabels::colours`)
    /// without preprocessing or uploading the field again. Errors without labels, or for a
    /// palette of another length.
    fn set_label_colours(&mut self, colours: &[[f64; 3]]) -> anyhow::Result<()>;
    /// Draw the translucent `layers` over every frame from now on, itself (the GPU: passes 3
    /// and 4), with `map` the palette indices of every visible label (for the interfaces) and
    /// `to_map` world → the map's index space. Returns the bytes they take on the device, or
    /// `None` when the renderer leaves them to the caller, who composites them on the CPU
    /// (`cpu::composite`): the default.
    fn draw_translucent(
        &mut self,
        _layers: &[&crate::field::label_layers::LabelLayer],
        _map: &crate::volume::LabelMap,
        _to_map: &glam::DMat4,
    ) -> anyhow::Result<Option<usize>> {
        Ok(None)
    }
    /// Draw `field` from now on (a live edit), keeping what the renderer set up (the device,
    /// its pipelines). Errors for a renderer with labels, whose label bricks the field would
    /// no longer match.
    fn replace_field(&mut self, field: &crate::field::Field) -> anyhow::Result<()>;
    /// [`Renderer::replace_field`] after a live edit that changed the values of `field` inside
    /// `changed` only (field voxels), with the scene's labels (edited too) when it has them: a
    /// backend that keeps derived data (the GPU's bricks) rebuilds only what reads that box.
    fn update_field(
        &mut self,
        field: &crate::field::Field,
        changed: &crate::field::edit::VoxelBox,
        labels: Option<&crate::field::FieldLabels>,
    ) -> anyhow::Result<()>;
}

/// The check both backends make before taking new label colours: `current` is the palette now.
pub fn check_palette(current: Option<usize>, colours: &[[f64; 3]]) -> anyhow::Result<()> {
    let Some(n) = current else {
        anyhow::bail!("the field was made without labels: there are no label colours to set");
    };
    if colours.len() != n {
        anyhow::bail!("{} colours for a palette of {n}", colours.len());
    }
    if !colours.iter().flatten().all(|c| (0.0..=1.0).contains(c)) {
        anyhow::bail!("label colours must be in [0, 1]");
    }
    Ok(())
}

impl Frame {
    pub fn hit_count(&self) -> usize {
        self.hits.iter().filter(|h| h.is_some()).count()
    }
}
