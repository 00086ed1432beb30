//! The open volume and its fields: the background jobs' results applied, the home and preset
//! cameras, a new field, another file, another label selection, the file followed on disk.

use super::*;
use crate::cpu::composite::Translucency;
use crate::field::gpu_layout::BrickLayout;
use crate::field::label_layers::LabelLayer;

impl Running {
    pub(super) fn apply_job_events(&mut self) -> Result<()> {
        for e in self.jobs.poll() {
            match e {
                Event::Opened {
                    path,
                    info,
                    mask,
                    labels,
                    reloaded,
                } => {
                    if let Some(w) = self.watch.as_mut().filter(|w| w.path() != path) {
                        // Another file was opened: follow that one.
                        *w = watch::FileWatch::new(&path);
                    }
                    // The selection (rule, label set) stays: it is what was asked for.
                    let sc = &mut self.scene;
                    sc.path = Some(path);
                    sc.info = Some(info);
                    sc.mask = Some(mask);
                    sc.labels = labels;
                    sc.improving = true;
                    if !reloaded {
                        // A file changed on disk keeps the field on screen until the new
                        // one arrives, and the camera.
                        sc.field = None;
                        self.home = None;
                    }
                    self.error = None;
                }
                Event::Field {
                    kind,
                    prepared,
                    last,
                } => {
                    // A field of the mask itself: every shown label is opaque.
                    self.layers = None;
                    let labels = self.scene.labels.clone();
                    self.install_field(kind, *prepared, labels.as_deref(), last, false)?;
                    if let Some(r) = self.renderer.as_mut() {
                        r.clear_translucent()?;
                    }
                }
                Event::Styled {
                    kind,
                    opaque,
                    translucency,
                    bounds,
                    seconds,
                    layers_made: _,
                    last,
                } => {
                    // Framed on every visible label's surface, not on the opaque ones'.
                    let framed = self.home.is_none();
                    // Labels the GPU draws translucent get half the memory budget.
                    let beside =
                        translucency.is_some() && self.controls.translucent_on.gpu(&self.ctx);
                    match opaque {
                        Some((prepared, labels)) => {
                            self.install_field(kind, *prepared, Some(&labels), last, beside)?;
                            // Colours picked while the fields were made.
                            if let (Some(r), Some(l)) =
                                (self.renderer.as_mut(), self.scene.labels.as_ref())
                            {
                                Renderer::set_label_colours(r, &l.colours)?;
                            }
                        }
                        None => {
                            if let Some(r) = self.renderer.as_mut().filter(|r| r.in_flight()) {
                                r.finish()?;
                            }
                            self.renderer = None;
                            self.scene.field = None;
                            if last {
                                self.controls.follow(kind);
                            }
                        }
                    }
                    self.install_layers(translucency)?;
                    self.latest = LatestRender::None;
                    self.scene.bounds = Some(bounds);
                    self.scene.improving = !last;
                    self.scene.styled_seconds = Some(seconds);
                    if framed {
                        self.home_camera();
                    }
                    self.refinement.reset();
                    self.changed();
                }
                Event::Failed(msg) => {
                    if self.automated() {
                        // Nothing will ever be drawn: fail instead of waiting.
                        return Err(anyhow!(msg));
                    }
                    eprintln!("tricast: error: {msg}");
                    self.error = Some(msg);
                    self.scene.improving = false;
                }
            }
        }
        Ok(())
    }

    /// Draw `translucency`'s labels from the next frame: by the renderer (on a GPU; a renderer
    /// of no surface when no label is opaque) or by the CPU compositor.
    fn install_layers(&mut self, translucency: Option<Box<Translucency>>) -> Result<()> {
        let on_gpu = self.controls.translucent_on.gpu(&self.ctx);
        if let Some(r) = self.renderer.as_mut() {
            r.clear_translucent()?;
        }
        match translucency {
            None => self.layers = None,
            Some(t) if on_gpu => {
                self.layers = None;
                if self.renderer.is_none() {
                    let (field, labels) = crate::scene::no_surface(self.scene.labels.as_deref())
                        .map_err(|e| anyhow!(e))?;
                    let layout = BrickLayout::new(&field);
                    self.renderer = Some(GpuRenderer::with_layout_and_labels(
                        self.ctx.clone(),
                        &field,
                        &layout,
                        labels.as_ref(),
                    )?);
                }
                let layers: Vec<&LabelLayer> = t.layers.iter().map(|l| &l.layer).collect();
                if let Some(r) = self.renderer.as_mut() {
                    Renderer::draw_translucent(r, &layers, &t.map, t.to_map())?;
                }
            }
            Some(t) => match self.layers.as_mut() {
                Some(layers) => layers.replace(t),
                None => self.layers = Some(layers::ViewLayers::new(self.ctx.clone(), t)),
            },
        }
        Ok(())
    }

    /// How many translucent labels are drawn (by the renderer or the compositor).
    pub(super) fn translucent_count(&self) -> usize {
        self.layers.as_ref().map_or_else(
            || self.renderer.as_ref().map_or(0, |r| r.translucent_count()),
            |l| l.count(),
        )
    }

    /// Show the field of a job on the renderer (`labels`: the labels it colours by), its bricks
    /// within half the memory budget when `beside_layers` (translucent labels drawn beside it).
    fn install_field(
        &mut self,
        kind: crate::field::FieldKind,
        prepared: jobs::Prepared,
        labels: Option<&FieldLabels>,
        last: bool,
        beside_layers: bool,
    ) -> Result<()> {
        let (field, layout) = (&prepared.field, &prepared.layout);
        match self.renderer.as_mut() {
            Some(r) => {
                r.set_layers_beside_field(beside_layers);
                r.replace_field(field, layout, labels)?
            }
            None => {
                let mut r =
                    GpuRenderer::with_layout_and_labels(self.ctx.clone(), field, layout, labels)?;
                if beside_layers {
                    r.make_room_for_layers(field, layout, labels)?;
                } else {
                    r.set_layers_beside_field(false);
                }
                self.renderer = Some(r);
            }
        }
        // The replaced field's frame buffers are gone: nothing in flight remains.
        self.latest = LatestRender::None;
        self.scene.bounds = prepared.field.inside_bounds_world();
        if self.home.is_none() {
            self.home_camera();
        }
        self.scene.field = Some((prepared.field, kind, prepared.seconds));
        self.scene.improving = !last;
        if last {
            self.controls.follow(kind);
        }
        self.refinement.reset();
        self.changed();
        Ok(())
    }

    /// Frame the shown surface from the home direction.
    pub(super) fn home_camera(&mut self) {
        let Some((lo, hi)) = self.scene.bounds else {
            return;
        };
        let aspect = self.view_px.0 as f64 / self.view_px.1.max(1) as f64;
        let up = self.controls.up;
        let cam = Camera::framing_from(
            lo,
            hi,
            aspect,
            up.home_view(),
            up.vector(),
            self.controls.fov,
        );
        let mut v = ViewCamera::from_camera(&cam);
        v.navigation = self.controls.navigation;
        self.home = Some(v);
        self.camera = v;
    }

    pub(super) fn preset(&mut self, i: usize) {
        let Some((lo, hi)) = self.scene.bounds else {
            return;
        };
        let dir = DVec3::from_array(panel::PRESETS[i].1);
        let mut up = self.controls.up.vector();
        if dir.cross(up).length() < 1e-6 {
            up = if up.z.abs() > 0.5 { DVec3::Y } else { DVec3::Z };
        }
        let aspect = self.view_px.0 as f64 / self.view_px.1.max(1) as f64;
        let cam = Camera::framing_from(lo, hi, aspect, dir, up, self.controls.fov);
        let mut v = ViewCamera::from_camera(&cam);
        v.navigation = self.controls.navigation;
        self.camera = v;
        self.changed();
    }

    pub(super) fn refield(&mut self) {
        if !self.scene.styled.all_opaque() {
            self.restyle();
            return;
        }
        if let Some(mask) = self.scene.mask.clone() {
            let kind = self.controls.field_kind();
            // The smooth field takes seconds: show the fast one meanwhile unless it is on screen.
            let preview = matches!(self.controls.field, FieldChoice::Smooth)
                && !matches!(
                    self.scene.field.as_ref().map(|f| f.1),
                    Some(crate::field::FieldKind::Gray { .. })
                );
            self.scene.improving = true;
            self.jobs.field(mask, kind, preview);
        }
    }

    /// `--watch`: read the open file again when it changed on disk (not while a job runs: a
    /// change during one is seen at the next poll after it).
    pub(super) fn follow_file(&mut self) {
        if self.jobs.busy() {
            return;
        }
        let Some(w) = self.watch.as_mut() else {
            return;
        };
        if !w.changed(Instant::now()) {
            return;
        }
        let path = w.path().to_path_buf();
        eprintln!(
            "tricast: {} changed on disk: reading it again",
            path.display()
        );
        let shown = match (&self.scene.mask, &self.scene.field, self.scene.improving) {
            (Some(mask), Some((field, _, _)), false) => Some(jobs::Shown {
                mask: mask.clone(),
                field: field.clone(),
                labels: self.scene.labels.clone(),
            }),
            _ => None,
        };
        self.scene.improving = true;
        self.jobs.reload_selection(
            path,
            jobs::ViewSelection {
                rule: self.scene.rule,
                labels: self.scene.label_set.clone(),
                colours: self.scene.colour_table.clone(),
                opacity: self.scene.styled.clone(),
            },
            self.controls.field_kind(),
            shown,
        );
    }

    /// Open a file: a label map (more than one nonzero value) shows all its labels.
    pub(super) fn open(&mut self, path: PathBuf) {
        self.error = None;
        self.scene.improving = true;
        self.scene.rule = MaskRule::NonZero;
        self.scene.label_set = None;
        self.scene.colour_table = None;
        self.reset_opacity();
        self.jobs
            .open(path, MaskRule::NonZero, None, self.controls.field_kind());
    }

    /// Show another selection of labels of the open file (re-reads it in the background).
    pub(super) fn show_labels(&mut self, set: Option<LabelSet>) {
        let Some(path) = self.scene.path.clone() else {
            return;
        };
        self.error = None;
        self.scene.improving = true;
        self.scene.label_set = set.clone();
        self.reset_opacity();
        let selection = jobs::ViewSelection {
            colours: self.scene.colour_table.clone(),
            ..jobs::ViewSelection::opaque(self.scene.rule, set)
        };
        self.jobs
            .open_selection(path, selection, self.controls.field_kind());
    }

    /// Give the label at palette index `i` a new colour: on the opaque labels' renderer at
    /// once, on the translucent layers from the next frame.
    pub(super) fn recolour(&mut self, i: usize, rgb: [f64; 3]) -> Result<()> {
        let Some(labels) = self.scene.labels.as_mut() else {
            return Ok(());
        };
        let labels = Arc::make_mut(labels);
        let Some(c) = labels.colours.get_mut(i) else {
            return Ok(());
        };
        *c = rgb;
        if let Some(r) = self.renderer.as_mut() {
            if r.in_flight() {
                r.finish()?;
                self.latest = LatestRender::None;
            }
            // The opaque labels' palette has the same indices (hidden ones have no voxel).
            Renderer::set_label_colours(r, &labels.colours)?;
        }
        self.changed();
        Ok(())
    }

    /// Every label opaque again (another file or selection).
    fn reset_opacity(&mut self) {
        self.scene.styled = LabelOpacity::default();
        self.controls.label_opacity = LabelOpacity::default();
    }

    /// The panel changed a label's opacity: preprocess again when a label moved between
    /// hidden, translucent and opaque (the translucent ones' opacity is applied per frame).
    pub(super) fn restyle_if_split_changed(&mut self) {
        let Some(labels) = self.scene.labels.as_ref() else {
            return;
        };
        let values = &labels.map.values[1..];
        if !self
            .controls
            .label_opacity
            .splits_alike(&self.scene.styled, values)
        {
            self.scene.styled = self.controls.label_opacity.clone();
            self.restyle();
        }
        self.changed();
    }

    /// Preprocess the shown labels for `scene.styled` in the background.
    fn restyle(&mut self) {
        let (Some(labels), Some(mask)) = (self.scene.labels.clone(), self.scene.mask.as_ref())
        else {
            return;
        };
        self.error = None;
        self.scene.improving = true;
        self.jobs.restyle(
            labels,
            mask.affine,
            self.scene.styled.clone(),
            self.controls.field_kind(),
        );
    }
}
