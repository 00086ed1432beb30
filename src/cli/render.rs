//! `tricast render`: one frame to PNG (and optionally the G-buffer).

use super::common::{
    input_path, load_field, load_input_with_opacity, parse_size, parse_vec3, FieldArgs, MaskArgs,
    OpacityArgs,
};
use anyhow::{Context, Result};
use glam::DVec3;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use tricast::field::{Field, FieldKind, FieldLabels};
use tricast::gpu::{WarmDevice, WarmingDevice};
use tricast::progress::Progress;
use tricast::render::Renderer;
use tricast::render::{
    write_gbuffer_npy, write_png, AnimationOutput, AnimationWriter, Camera, CameraRequest,
    ClipPlane, Filter, Mode, NormalMethod, RenderSettings, DEFAULT_FPS, MAX_CLIP_PLANES,
};
use tricast::scene::{LabelOpacity, Scene, SceneOptions, Selected};

pub use tricast::scene::Backend;

#[derive(Debug, Clone, clap::Args)]
pub struct BackendArgs {
    /// Which renderer draws the image.
    #[arg(long, value_enum, default_value_t = Backend::Gpu)]
    pub backend: Backend,
    #[command(flatten)]
    pub gpu: DeviceArgs,
}

/// Which Vulkan device, and how much of its memory the bricks may take.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct DeviceArgs {
    /// Vulkan device: index or name substring (see `tricast devices`); default: the best one.
    #[arg(long, value_name = "NAME|INDEX")]
    pub device: Option<String>,
    /// Device memory (MiB) the bricks may take (the field's, at most half of it beside
    /// translucent labels, then the translucent labels'); beyond it they are streamed through a
    /// pool of that size, tile by tile [default: half the device's memory].
    #[arg(long, value_name = "MIB")]
    pub gpu_memory: Option<u64>,
}

/// The renderer for a field: the CPU reference or the GPU (with the validation layer when
/// `TRICAST_VALIDATION=1`).
pub fn make_renderer(field: Field, backend: Backend, device: &DeviceArgs) -> Result<Scene> {
    make_labelled_renderer(field, None, backend, device)
}

/// [`make_renderer`], colouring hits by their labels when `labels` is given; says on stderr
/// which GPU holds how many bytes of bricks.
pub fn make_labelled_renderer(
    field: Field,
    labels: Option<FieldLabels>,
    backend: Backend,
    device: &DeviceArgs,
) -> Result<Scene> {
    make_renderer_on(field, labels, backend, device, None)
}

/// The scene options of `device` on `backend` for a field of `kind`.
fn scene_options(kind: FieldKind, backend: Backend, device: &DeviceArgs) -> SceneOptions {
    let mut opts = SceneOptions::new(kind, backend);
    opts.device = device.device.clone();
    opts.gpu_memory_mib = device.gpu_memory;
    opts
}

/// [`make_labelled_renderer`] on a device opened while the field was made.
fn make_renderer_on(
    field: Field,
    labels: Option<FieldLabels>,
    backend: Backend,
    device: &DeviceArgs,
    warm: Option<WarmingDevice>,
) -> Result<Scene> {
    let opts = scene_options(field.kind, backend, device);
    let scene = Scene::from_field_on(field, labels, &opts, warm)?;
    report_device(&scene);
    Ok(scene)
}

/// Say on stderr which GPU holds how many bytes of bricks.
fn report_device(scene: &Scene) {
    if let Some(d) = &scene.device {
        let label_bricks = if scene.labelled() {
            format!(", label bricks {:.1} MiB", d.label_bytes as f64 / 1048576.0)
        } else {
            String::new()
        };
        let layers = if d.layer_bytes > 0 {
            format!(
                ", translucent labels {:.1} MiB",
                d.layer_bytes as f64 / 1048576.0
            )
        } else {
            String::new()
        };
        let pool = match d.pool {
            Some(p) => format!(
                ", streamed through a pool of {:.1} MiB ({} bricks; --gpu-memory)",
                p.bytes as f64 / 1048576.0,
                p.slots
            ),
            None => String::new(),
        };
        eprintln!(
            "device: {} ({}), field bricks {:.1} MiB{label_bricks}{layers}{pool}",
            d.name,
            d.kind,
            d.field_bytes as f64 / 1048576.0
        );
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct CameraArgs {
    /// Eye position (world coordinates of the file's affine).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub eye: Option<DVec3>,
    /// Look-at point (world); default the centre of the mask.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub target: Option<DVec3>,
    /// Up direction (world); default +z.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub up: Option<DVec3>,
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 30.0)]
    pub fov: f64,
    /// Default viewing direction (target → eye) and up, when the input has a known one.
    #[arg(skip)]
    pub preset: Option<(DVec3, DVec3)>,
}

pub use tricast::render::BUNNY_VIEW;

impl CameraArgs {
    /// The camera: as given, with the rest from a framing of the mask's bounds.
    pub fn camera(&self, field: &Field, aspect: f64) -> Result<Camera> {
        let bounds = field
            .inside_bounds_world()
            .context("the mask has no inside voxels")?;
        self.framing(bounds, aspect)
    }

    /// The camera: as given, with the rest from a framing of `bounds` (world).
    pub fn framing(&self, bounds: (DVec3, DVec3), aspect: f64) -> Result<Camera> {
        let request = CameraRequest {
            eye: self.eye,
            target: self.target,
            up: self.up,
            fov_y_deg: self.fov,
            view: self.preset,
        };
        request.camera(bounds, aspect).map_err(anyhow::Error::msg)
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct ViewArgs {
    /// Image size.
    #[arg(long, value_parser = parse_size, default_value = "640x480")]
    pub size: (usize, usize),
    #[command(flatten)]
    pub camera: CameraArgs,
    /// Interpolant.
    #[arg(long, value_enum, default_value_t = Filter::Tricubic)]
    pub filter: Filter,
    /// Casting mode (SPEC §5).
    #[arg(long, value_enum, default_value_t = Mode::Full)]
    pub mode: Mode,
    /// Normal method.
    #[arg(long, value_enum, default_value_t = NormalMethod::Gradient)]
    pub normals: NormalMethod,
    #[command(flatten)]
    pub clip: ClipArgs,
    #[command(flatten)]
    pub field: FieldArgs,
    #[command(flatten)]
    pub mask: MaskArgs,
}

impl ViewArgs {
    pub fn settings(&self, field: &Field) -> Result<RenderSettings> {
        let bounds = field
            .inside_bounds_world()
            .context("the mask has no inside voxels")?;
        self.settings_for(bounds)
    }

    /// The settings for a mask whose inside voxels' centres lie in `bounds` (world).
    pub fn settings_for(&self, bounds: (DVec3, DVec3)) -> Result<RenderSettings> {
        let (w, h) = self.size;
        let mut s = RenderSettings::new(w, h, self.camera.framing(bounds, w as f64 / h as f64)?);
        s.filter = self.filter;
        s.mode = self.mode;
        s.normals = self.normals;
        s.clip = self.clip.planes()?;
        Ok(s)
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct ClipArgs {
    /// A clipping plane in world coordinates: keeps NX·x + NY·y + NZ·z ≤ D and draws the cut
    /// face where it crosses the inside (repeatable; at most 6 planes with --clip-box's).
    #[arg(long, value_name = "NX,NY,NZ,D", allow_hyphen_values = true)]
    pub clip: Vec<String>,
    /// Keep only the world box X0,Y0,Z0,X1,Y1,Z1 (six clipping planes).
    #[arg(long, value_name = "X0,Y0,Z0,X1,Y1,Z1", allow_hyphen_values = true)]
    pub clip_box: Option<String>,
}

impl ClipArgs {
    /// The planes of --clip and --clip-box.
    pub fn planes(&self) -> Result<Vec<ClipPlane>> {
        let mut planes: Vec<ClipPlane> = self
            .clip
            .iter()
            .map(|t| ClipPlane::parse(t).map_err(anyhow::Error::msg))
            .collect::<Result<_>>()?;
        if let Some(text) = &self.clip_box {
            let v: Vec<f64> = text
                .split(',')
                .map(|s| s.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .ok()
                .filter(|v: &Vec<f64>| v.len() == 6)
                .with_context(|| format!("--clip-box {text}: six numbers X0,Y0,Z0,X1,Y1,Z1"))?;
            let (lo, hi) = (DVec3::new(v[0], v[1], v[2]), DVec3::new(v[3], v[4], v[5]));
            planes.extend(ClipPlane::box_planes(lo, hi).map_err(anyhow::Error::msg)?);
        }
        if planes.len() > MAX_CLIP_PLANES {
            anyhow::bail!(
                "{} clipping planes: at most {MAX_CLIP_PLANES} (a --clip-box is six)",
                planes.len()
            );
        }
        Ok(planes)
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// Volume file (.nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .npy, .raw/.json, Zarr) or tricast
    /// store (`tricast preprocess`); default: the bundled bunny.
    pub file: Option<PathBuf>,
    /// Output PNG (replaced if it exists); with --turntable a .gif or a frame pattern such as
    /// frames_%03d.png.
    #[arg(short, long, default_value = "tricast.png")]
    pub output: PathBuf,
    /// A turntable: N frames of a full turn of the eye about the up axis through the target.
    #[arg(long, value_name = "N")]
    pub turntable: Option<usize>,
    /// Frames per second of a turntable GIF.
    #[arg(long, default_value_t = DEFAULT_FPS)]
    pub fps: f64,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Also write the G-buffer as NumPy float32 (H, W, 8): hit, point xyz, normal xyz (world),
    /// label (0 without labels).
    #[arg(long, value_name = "OUT.npy")]
    pub gbuffer: Option<PathBuf>,
    #[command(flatten)]
    pub opacity: OpacityArgs,
    #[command(flatten)]
    pub view: ViewArgs,
}

pub fn run(a: RenderArgs) -> Result<ExitCode> {
    let path = input_path(a.file.as_deref())?;
    let mut a = a;
    if a.file.is_none() {
        a.view.camera.preset = Some(BUNNY_VIEW);
    }
    let kind = a.view.field.kind()?;
    a.view.clip.planes()?; // bad planes fail before the preprocessing
                           // An animation's output is checked before the preprocessing.
    let turntable = match a.turntable {
        None => None,
        Some(n) => {
            if !(2..=MAX_TURNTABLE_FRAMES).contains(&n) {
                anyhow::bail!("--turntable takes 2 to {MAX_TURNTABLE_FRAMES} frames, not {n}");
            }
            if a.gbuffer.is_some() {
                anyhow::bail!("--gbuffer writes one frame's G-buffer: not with --turntable");
            }
            Some((
                n,
                AnimationWriter::new(AnimationOutput::of(&a.output)?, a.fps)?,
            ))
        }
    };
    let (mut renderer, settings) = match a.opacity.for_input(&path, &a.view.mask)? {
        Some(opacity) => translucent_scene(&path, &a, &opacity, kind)?,
        None => {
            // The device opens, and the frame's pipelines compile, while the field is made:
            // neither needs it (on lavapipe together ≈ 0.3 s of one core).
            let warm = (a.backend.backend == Backend::Gpu).then(|| {
                let opts = scene_options(kind, a.backend.backend, &a.backend.gpu);
                let v = &a.view;
                let labels = v.mask.labels.is_some() || v.mask.label.is_some();
                WarmDevice::start(&opts.gpu_options(), v.mode, v.filter, v.normals, labels)
            });
            let drawn = load_field(
                &path,
                &a.view.mask,
                kind,
                a.view.field.explicit(),
                false,
                true,
            )?;
            let field = drawn.field;
            let settings = a.view.settings(&field)?;
            let renderer =
                make_renderer_on(field, drawn.labels, a.backend.backend, &a.backend.gpu, warm)?;
            (renderer, settings)
        }
    };
    if let Some((n, writer)) = turntable {
        return render_turntable(&mut renderer, &settings, n, writer);
    }
    let t = Instant::now();
    let frame = renderer.render(&settings)?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let c = settings.camera;
    let passes: Vec<String> = frame
        .timings
        .iter()
        .map(|(n, t)| format!("{n} {t:.1} ms"))
        .collect();
    let pool = match frame.stats.pool_tiles {
        0 => String::new(),
        n => format!(
            ", {n} tiles, {} bricks streamed",
            frame.stats.bricks_streamed
        ),
    };
    eprintln!(
        "{}: {}x{} {} {} {} normals in {:.0} ms [{}] ({} rays, {} hits{pool}); eye {:.4},{:.4},{:.4} target {:.4},{:.4},{:.4}",
        renderer.name(),
        settings.width,
        settings.height,
        settings.filter.name(),
        settings.mode.name(),
        settings.normals.name(),
        ms,
        passes.join(", "),
        frame.stats.rays_cast,
        frame.hit_count(),
        c.eye.x,
        c.eye.y,
        c.eye.z,
        c.target.x,
        c.target.y,
        c.target.z
    );
    write_png(&a.output, frame.width, frame.height, &frame.rgba)?;
    eprintln!("wrote {}", a.output.display());
    if let Some(g) = &a.gbuffer {
        write_gbuffer_npy(g, &frame)?;
        eprintln!("wrote {}", g.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The scene of a label map with `--opacity`: the opaque labels in one field on the chosen
/// backend, each translucent label in its own.
fn translucent_scene(
    path: &std::path::Path,
    a: &RenderArgs,
    opacity: &LabelOpacity,
    kind: tricast::field::FieldKind,
) -> Result<(Scene, RenderSettings)> {
    let input = load_input_with_opacity(path, &a.view.mask, opacity, kind, true)?;
    let mut opts = SceneOptions::new(kind, a.backend.backend);
    opts.device = a.backend.gpu.device.clone();
    opts.gpu_memory_mib = a.backend.gpu.gpu_memory;
    let t = Instant::now();
    let selected = Selected {
        mask: input.mask,
        labels: input.labels,
        translucent: input.translucent,
    };
    let scene = {
        let bars = super::progress::Bars::stderr();
        Scene::from_selected(selected, &opts, &bars)?
    };
    eprintln!(
        "preprocessed the {} field{} in {:.0} ms",
        kind.name(),
        match scene.translucent_labels().len() {
            0 => String::new(),
            n => format!(
                " (and {n} translucent label{})",
                if n == 1 { "" } else { "s" }
            ),
        },
        t.elapsed().as_secs_f64() * 1e3
    );
    report_device(&scene);
    let settings = a.view.settings_for(scene.bounds_world())?;
    Ok((scene, settings))
}

/// The most frames a turntable may have (a minute at 60 frames per second).
const MAX_TURNTABLE_FRAMES: usize = 3600;

/// Render `n` frames of a full turn about the camera's up axis through its target.
fn render_turntable(
    renderer: &mut Scene,
    settings: &RenderSettings,
    n: usize,
    mut writer: AnimationWriter,
) -> Result<ExitCode> {
    let t = Instant::now();
    {
        let bars = super::progress::Bars::stderr();
        bars.stage("turntable", n as u64);
        for i in 0..n {
            let mut s = settings.clone();
            s.camera = settings
                .camera
                .orbited(std::f64::consts::TAU * i as f64 / n as f64);
            let frame = renderer.render(&s)?;
            writer.push(frame.width, frame.height, &frame.rgba)?;
            bars.advance(1);
        }
    }
    let written = writer.finish()?;
    eprintln!(
        "{}: {n} frames {}x{} in {:.1} s",
        renderer.name(),
        settings.width,
        settings.height,
        t.elapsed().as_secs_f64()
    );
    match written.as_slice() {
        [one] => eprintln!("wrote {}", one.display()),
        [first, .., last] => eprintln!("wrote {} … {}", first.display(), last.display()),
        [] => {}
    }
    Ok(ExitCode::SUCCESS)
}
