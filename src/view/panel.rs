//! The egui side panel: what the user can change (field, filter, modes, normals, shading,
//! camera, screenshot, file) and what they can read (volume, device, field, timings, fps).

use super::controls::Navigation;
use super::refine::Quality;
use crate::field::{FieldKind, FieldLabels, DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT};
use crate::render::{Filter, Mode, NormalMethod, RenderStats, Shading};
use crate::volume::{LabelSet, VolumeInfo};
use egui::{ComboBox, Slider, Ui};

/// The field the user asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldChoice {
    Gray,
    Smooth,
    Binary,
}

impl FieldChoice {
    pub fn of(kind: FieldKind) -> FieldChoice {
        match kind {
            FieldKind::Binary => FieldChoice::Binary,
            FieldKind::Gray { .. } => FieldChoice::Gray,
            FieldKind::Smooth { .. } => FieldChoice::Smooth,
        }
    }
    fn label(self) -> &'static str {
        match self {
            FieldChoice::Gray => "gray (g + h, fast)",
            FieldChoice::Smooth => "smooth (sign-constrained)",
            FieldChoice::Binary => "binary (±0.5)",
        }
    }
}

/// Axis-aligned preset views: direction from the target to the eye, with a name in RAS terms.
pub const PRESETS: [(&str, [f64; 3]); 6] = [
    ("+x right", [1.0, 0.0, 0.0]),
    ("−x left", [-1.0, 0.0, 0.0]),
    ("+y front", [0.0, 1.0, 0.0]),
    ("−y back", [0.0, -1.0, 0.0]),
    ("+z top", [0.0, 0.0, 1.0]),
    ("−z bottom", [0.0, 0.0, -1.0]),
];

/// The world axis that points up on screen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpAxis {
    X,
    Y,
    Z,
}

impl UpAxis {
    pub fn vector(self) -> glam::DVec3 {
        match self {
            UpAxis::X => glam::DVec3::X,
            UpAxis::Y => glam::DVec3::Y,
            UpAxis::Z => glam::DVec3::Z,
        }
    }

    /// The home viewing direction (target → eye) for this up axis: the RAS default (front
    /// right, a little above, for +z up) turned so that +z goes to this axis.
    pub fn home_view(self) -> glam::DVec3 {
        let v = glam::DVec3::new(0.55, -1.0, 0.45);
        match self {
            UpAxis::Z => v,
            // x→x, y→−z, z→y
            UpAxis::Y => glam::DVec3::new(v.x, v.z, -v.y),
            // x→y, y→z, z→x
            UpAxis::X => glam::DVec3::new(v.z, v.x, v.y),
        }
    }

    fn name(self) -> &'static str {
        match self {
            UpAxis::X => "+x",
            UpAxis::Y => "+y",
            UpAxis::Z => "+z",
        }
    }
}

/// The settings the panel edits.
#[derive(Debug, Clone)]
pub struct Controls {
    pub field: FieldChoice,
    pub h_weight: f64,
    pub h_offset: f64,
    pub filter: Filter,
    pub normals: NormalMethod,
    pub progressive: bool,
    pub moving_mode: Mode,
    pub resting_mode: Mode,
    pub shading: Shading,
    pub headlight: bool,
    /// Light direction relative to the camera, degrees (azimuth to the right, elevation up).
    pub light_azimuth: f64,
    pub light_elevation: f64,
    pub fov: f64,
    /// Which world axis is up (medical volumes: +z; many models: +y).
    pub up: UpAxis,
    pub navigation: Navigation,
    pub screenshot_size: (u32, u32),
    pub open_path: String,
    /// Labels ticked in the label picker (applied with its button).
    pub picked_labels: Vec<i64>,
    /// Clipping planes (`--clip` / `--clip-box` give the first ones).
    pub clip: Vec<super::clip_panel::ViewPlane>,
    /// Opacity of the shown labels (`--opacity`; the label list edits it).
    pub label_opacity: crate::scene::LabelOpacity,
    /// Where the translucent labels are cast and blended.
    pub translucent_on: super::layers::LayersOn,
    pub mesh: super::mesh_export::MeshControls,
}

impl Default for Controls {
    fn default() -> Self {
        Controls {
            field: FieldChoice::Smooth,
            h_weight: DEFAULT_H_WEIGHT,
            h_offset: DEFAULT_H_OFFSET,
            filter: Filter::Tricubic,
            normals: NormalMethod::Gradient,
            progressive: true,
            moving_mode: Mode::Coarse3,
            resting_mode: Mode::Full,
            shading: Shading::default(),
            headlight: false,
            light_azimuth: -30.0,
            light_elevation: 35.0,
            fov: 30.0,
            up: UpAxis::Z,
            navigation: Navigation::Orbit,
            screenshot_size: (1280, 960),
            open_path: String::new(),
            picked_labels: Vec::new(),
            clip: Vec::new(),
            label_opacity: crate::scene::LabelOpacity::default(),
            translucent_on: super::layers::LayersOn::Auto,
            mesh: Default::default(),
        }
    }
}

impl Controls {
    /// Show `kind` as the chosen field (a store opens with its own).
    pub fn follow(&mut self, kind: FieldKind) {
        match kind {
            FieldKind::Gray { h_weight, h_offset } => {
                self.field = FieldChoice::Gray;
                self.h_weight = h_weight;
                self.h_offset = h_offset;
            }
            FieldKind::Smooth { .. } => self.field = FieldChoice::Smooth,
            FieldKind::Binary => self.field = FieldChoice::Binary,
        }
    }

    /// The field kind these controls ask for.
    pub fn field_kind(&self) -> FieldKind {
        match self.field {
            FieldChoice::Gray => FieldKind::Gray {
                h_weight: self.h_weight,
                h_offset: self.h_offset,
            },
            FieldChoice::Smooth => FieldKind::Smooth {
                margin: crate::field::smooth::DEFAULT_MARGIN,
            },
            FieldChoice::Binary => FieldKind::Binary,
        }
    }
}

/// What the panel shows besides the controls.
pub struct Readout<'a> {
    pub file: Option<&'a str>,
    pub info: Option<&'a VolumeInfo>,
    pub device: &'a str,
    pub field_on_gpu: Option<(FieldKind, f64, usize)>,
    /// The background stage, seconds in it, and the share done when known.
    pub working: Option<(String, f64, Option<f64>)>,
    pub error: Option<&'a str>,
    pub on_screen: Option<(Quality, (u32, u32))>,
    pub pass_ms: &'a [(&'static str, f64)],
    /// The last frame's counters: the brick pool's tiles and bricks streamed, when it has one.
    pub frame_stats: &'a RenderStats,
    pub fps: f64,
    pub last_screenshot: Option<&'a str>,
    pub view_size: (u32, u32),
    /// The label selection on screen, and the shown labels with their colours.
    pub shown_labels: Option<&'a LabelSet>,
    pub labels: Option<&'a FieldLabels>,
    /// Translucent labels on screen and the seconds their fields took.
    pub styled: Option<(usize, f64)>,
    /// The mask's world bounds and the camera's viewing direction (for the clipping planes).
    pub bounds: Option<(glam::DVec3, glam::DVec3)>,
    pub forward: glam::DVec3,
    pub mesh: super::mesh_export::MeshReadout<'a>,
}

/// What the user asked for in this frame besides setting changes.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Requests {
    pub refield: bool,
    pub reset_camera: bool,
    pub preset: Option<usize>,
    pub screenshot: bool,
    /// Save the surface as a mesh file.
    pub save_mesh: bool,
    pub open: Option<String>,
    /// Show these labels (`Some(None)`: back to the plain mask).
    pub labels: Option<Option<LabelSet>>,
    /// The label list's opacity and colour edits.
    pub label_edits: super::label_panel::LabelEdits,
    /// Some setting that changes the image changed.
    pub changed: bool,
}

fn mode_combo(ui: &mut Ui, id: &str, label: &str, mode: &mut Mode) -> bool {
    let mut changed = false;
    ComboBox::from_id_salt(id)
        .selected_text(mode.name())
        .show_ui(ui, |ui| {
            for m in Mode::ALL {
                changed |= ui.selectable_value(mode, m, m.name()).changed();
            }
        });
    ui.label(label);
    changed
}

pub fn panel(ui: &mut Ui, c: &mut Controls, r: &Readout) -> Requests {
    let mut q = Requests::default();
    egui::ScrollArea::vertical().show(ui, |ui| {
        ui.heading("tricast");
        ui.label(r.file.unwrap_or("no file"));
        if let Some(e) = r.error {
            ui.colored_label(egui::Color32::from_rgb(255, 110, 90), e);
        }
        if let Some((stage, secs, fraction)) = &r.working {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label(format!("{stage} … {secs:.1} s"));
            });
            if let Some(f) = fraction {
                ui.add(egui::ProgressBar::new(*f as f32).show_percentage());
            }
        }

        ui.collapsing("Volume", |ui| {
            if let Some(i) = r.info {
                ui.label(format!(
                    "{}×{}×{} {}, spacing {:.3}×{:.3}×{:.3}",
                    i.dims[0],
                    i.dims[1],
                    i.dims[2],
                    i.dtype,
                    i.spacing[0],
                    i.spacing[1],
                    i.spacing[2]
                ));
                ui.label(format!(
                    "inside {} voxels ({:.1} %), surface voxels {}",
                    i.inside,
                    100.0 * i.inside_fraction,
                    i.surface_voxels
                ));
                if i.labels().len() > 2 {
                    ui.label(format!("{} distinct values (labels)", i.labels().len()));
                }
            }
            ui.label(format!("device: {}", r.device));
            if let Some((kind, secs, bytes)) = r.field_on_gpu {
                ui.label(format!(
                    "on the GPU: {} field, {:.1} MiB, made in {:.1} s",
                    kind.name(),
                    bytes as f64 / 1048576.0,
                    secs
                ));
            }
        });

        if let Some(i) = r.info {
            let values: Vec<(i64, usize)> = i
                .labels()
                .iter()
                .copied()
                .filter(|(v, _)| *v != 0)
                .collect();
            if values.len() > 1 {
                ui.collapsing(format!("Labels ({})", values.len()), |ui| {
                    label_picker(ui, c, r, &values, &mut q);
                });
            }
        }
        if let Some(labels) = r.labels {
            if labels.map.values.len() > 2 || !c.label_opacity.all_opaque() {
                egui::CollapsingHeader::new("Shown labels: visibility, colour, opacity")
                    .default_open(!c.label_opacity.all_opaque())
                    .show(ui, |ui| {
                        q.label_edits = super::label_panel::label_list(
                            ui,
                            &mut c.label_opacity,
                            labels,
                            r.styled,
                        );
                    });
            }
        }

        ui.separator();
        ui.label("Field");
        let before = c.field;
        ComboBox::from_id_salt("field")
            .selected_text(c.field.label())
            .show_ui(ui, |ui| {
                for f in [FieldChoice::Smooth, FieldChoice::Gray, FieldChoice::Binary] {
                    ui.selectable_value(&mut c.field, f, f.label());
                }
            });
        q.refield |= c.field != before;
        if c.field == FieldChoice::Gray {
            // Re-preprocess only when the slider is let go: dragging must stay smooth.
            let w = ui.add(Slider::new(&mut c.h_weight, 0.0..=4.0).text("h weight"));
            let o = ui.add(Slider::new(&mut c.h_offset, 0.0..=1.0).text("h offset"));
            q.refield |= w.drag_stopped() || o.drag_stopped();
            q.refield |= (w.changed() && !w.dragged()) || (o.changed() && !o.dragged());
        }

        ui.separator();
        ui.label("Rendering");
        ui.horizontal(|ui| {
            for f in [Filter::Tricubic, Filter::Trilinear] {
                q.changed |= ui.selectable_value(&mut c.filter, f, f.name()).changed();
            }
        });
        ui.horizontal(|ui| {
            ui.label("normals");
            for n in [NormalMethod::Gradient, NormalMethod::Image] {
                q.changed |= ui.selectable_value(&mut c.normals, n, n.name()).changed();
            }
        });
        ui.horizontal(|ui| {
            q.changed |= mode_combo(ui, "resting", "at rest", &mut c.resting_mode);
        });
        q.changed |= ui
            .checkbox(&mut c.progressive, "progressive refinement")
            .changed();
        if c.progressive {
            ui.horizontal(|ui| {
                q.changed |= mode_combo(ui, "moving", "while moving", &mut c.moving_mode);
            });
        }

        ui.separator();
        ui.label("Light and material");
        q.changed |= ui.checkbox(&mut c.headlight, "headlight").changed();
        if !c.headlight {
            q.changed |= ui
                .add(Slider::new(&mut c.light_azimuth, -180.0..=180.0).text("light azimuth"))
                .changed();
            q.changed |= ui
                .add(Slider::new(&mut c.light_elevation, -90.0..=90.0).text("light elevation"))
                .changed();
        }
        let s = &mut c.shading;
        q.changed |= ui
            .add(Slider::new(&mut s.ambient, 0.0..=1.0).text("ambient"))
            .changed();
        q.changed |= ui
            .add(Slider::new(&mut s.diffuse, 0.0..=1.0).text("diffuse"))
            .changed();
        q.changed |= ui
            .add(Slider::new(&mut s.specular, 0.0..=1.0).text("specular"))
            .changed();
        q.changed |= ui
            .add(Slider::new(&mut s.shininess, 1.0..=200.0).text("shininess"))
            .changed();
        ui.horizontal(|ui| {
            q.changed |= colour_edit(ui, &mut s.colour);
            ui.label("surface");
            q.changed |= colour_edit(ui, &mut s.background);
            ui.label("background");
        });

        ui.separator();
        ui.label("Camera");
        ui.horizontal(|ui| {
            ui.selectable_value(&mut c.navigation, Navigation::Orbit, "orbit");
            ui.selectable_value(&mut c.navigation, Navigation::Fly, "fly");
            q.reset_camera |= ui.button("reset").clicked();
        });
        ui.horizontal(|ui| {
            ui.label("up");
            for a in [UpAxis::X, UpAxis::Y, UpAxis::Z] {
                if ui.selectable_value(&mut c.up, a, a.name()).changed() {
                    q.reset_camera = true;
                }
            }
        });
        ui.horizontal_wrapped(|ui| {
            for (i, (name, _)) in PRESETS.iter().enumerate() {
                if ui.button(*name).clicked() {
                    q.preset = Some(i);
                }
            }
        });
        q.changed |= ui
            .add(Slider::new(&mut c.fov, 5.0..=120.0).text("field of view °"))
            .changed();

        ui.separator();
        q.changed |= super::clip_panel::clip_section(ui, &mut c.clip, r.bounds, r.forward);

        ui.separator();
        ui.label("Frame");
        if let Some((quality, (w, h))) = r.on_screen {
            ui.label(format!(
                "on screen: {} at {}×{} ({:.0} %)",
                quality.mode.name(),
                w,
                h,
                quality.scale * 100.0
            ));
        }
        let (gpu, cpu) = super::split_pass_ms(r.pass_ms);
        for (name, ms) in r.pass_ms {
            ui.label(format!("{name}: {ms:.1} ms"));
        }
        if r.frame_stats.pool_tiles > 0 {
            ui.label(format!(
                "bricks through the pool (--gpu-memory): {} tiles, {} bricks streamed",
                r.frame_stats.pool_tiles, r.frame_stats.bricks_streamed
            ));
        }
        ui.label(if cpu > 0.0 {
            format!(
                "frame {:.1} ms (GPU {gpu:.1} + CPU {cpu:.1}), window {:.0} fps",
                gpu + cpu,
                r.fps
            )
        } else {
            format!("GPU {gpu:.1} ms per frame, window {:.0} fps", r.fps)
        });

        ui.separator();
        ui.horizontal(|ui| {
            ui.label("screenshot");
            let mut w = c.screenshot_size.0;
            let mut h = c.screenshot_size.1;
            ui.add(egui::DragValue::new(&mut w).range(16..=8192));
            ui.label("×");
            ui.add(egui::DragValue::new(&mut h).range(16..=8192));
            c.screenshot_size = (w, h);
        });
        ui.horizontal(|ui| {
            if ui.button("view size").clicked() {
                c.screenshot_size = r.view_size;
            }
            q.screenshot |= ui.button("save PNG").clicked();
        });
        if let Some(p) = r.last_screenshot {
            ui.label(p);
        }
        ui.separator();
        q.save_mesh = super::mesh_export::mesh_section(ui, &mut c.mesh, &r.mesh);

        ui.separator();
        ui.label("Open a file (or drop one on the window)");
        ui.horizontal(|ui| {
            ui.text_edit_singleline(&mut c.open_path);
            if ui.button("open").clicked() && !c.open_path.trim().is_empty() {
                q.open = Some(c.open_path.trim().to_string());
            }
        });

        ui.collapsing("Shortcuts", |ui| {
            egui::Grid::new("keys").show(ui, |ui| {
                for s in super::keys::SHORTCUTS {
                    ui.label(s.label());
                    ui.label(s.what);
                    ui.end_row();
                }
            });
        });
    });
    q
}

/// Tick labels to show, each in its colour; "show" re-reads the file with that selection.
fn label_picker(
    ui: &mut Ui,
    c: &mut Controls,
    r: &Readout,
    values: &[(i64, usize)],
    q: &mut Requests,
) {
    ui.label(match r.shown_labels {
        None => "showing: the mask (every nonzero voxel, one colour)".to_string(),
        Some(LabelSet::All) => "showing: every label, each in its colour".to_string(),
        Some(LabelSet::List(l)) => format!("showing: {} label(s)", l.len()),
    });
    ui.horizontal(|ui| {
        if ui.button("all labels").clicked() {
            q.labels = Some(Some(LabelSet::All));
        }
        if ui.button("plain mask").clicked() {
            q.labels = Some(None);
        }
        if ui.button("clear ticks").clicked() {
            c.picked_labels.clear();
        }
    });
    egui::ScrollArea::vertical()
        .id_salt("labels")
        .max_height(180.0)
        .show(ui, |ui| {
            for (v, count) in values {
                let mut on = c.picked_labels.contains(v);
                ui.horizontal(|ui| {
                    let colour = r.labels.and_then(|l| {
                        let i = l.map.values.iter().position(|x| x == v)?;
                        l.colours.get(i)
                    });
                    if let Some(rgb) = colour {
                        let col = egui::Color32::from_rgb(
                            (rgb[0] * 255.0) as u8,
                            (rgb[1] * 255.0) as u8,
                            (rgb[2] * 255.0) as u8,
                        );
                        let (rect, _) =
                            ui.allocate_exact_size(egui::vec2(12.0, 12.0), egui::Sense::hover());
                        ui.painter().rect_filled(rect, 2.0, col);
                    }
                    if ui
                        .checkbox(&mut on, format!("{v} ({count} voxels)"))
                        .changed()
                    {
                        if on {
                            c.picked_labels.push(*v);
                            c.picked_labels.sort_unstable();
                        } else {
                            c.picked_labels.retain(|x| x != v);
                        }
                    }
                });
            }
        });
    if ui
        .add_enabled(
            !c.picked_labels.is_empty(),
            egui::Button::new("show ticked labels"),
        )
        .clicked()
    {
        q.labels = Some(Some(LabelSet::List(c.picked_labels.clone())));
    }
}

/// Edit a display colour (the shading's colours are display values, as egui's sRGB bytes).
pub(super) fn colour_edit(ui: &mut Ui, rgb: &mut [f64; 3]) -> bool {
    let mut c = rgb.map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8);
    let changed = ui.color_edit_button_srgb(&mut c).changed();
    if changed {
        *rgb = c.map(|x| x as f64 / 255.0);
    }
    changed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn home_views_look_from_a_little_above_for_every_up_axis() {
        for a in [UpAxis::X, UpAxis::Y, UpAxis::Z] {
            let v = a.home_view().normalize();
            let up = a.vector();
            // A little above the horizon, never along the up axis.
            let elevation = v.dot(up).asin().to_degrees();
            assert!(elevation > 10.0 && elevation < 40.0, "{a:?}: {elevation}");
            // The same view up to the rotation: the same elevation for every axis.
            let z = UpAxis::Z.home_view().normalize().dot(glam::DVec3::Z);
            assert!((v.dot(up) - z).abs() < 1e-12);
        }
        assert_eq!(UpAxis::Z.home_view(), glam::DVec3::new(0.55, -1.0, 0.45));
    }
}
