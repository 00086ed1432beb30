//! The egui side: the keyboard shortcuts, the panel and what its requests change.

use super::*;
use keys::KeyAction;

impl Running {
    /// Keyboard and timing: fly motion, shortcuts.
    pub(super) fn keys(&mut self, ctx: &egui::Context) -> panel::Requests {
        let mut q = panel::Requests::default();
        if ctx.egui_wants_keyboard_input() {
            return q;
        }
        let (m, pressed) = ctx.input(|i| {
            (
                keys::held_motion(|k| i.key_down(k), i.modifiers.shift),
                keys::pressed_actions(|k| i.key_pressed(k)),
            )
        });
        for action in pressed {
            match action {
                KeyAction::ToggleNavigation => {
                    self.controls.navigation = match self.controls.navigation {
                        Navigation::Orbit => Navigation::Fly,
                        Navigation::Fly => Navigation::Orbit,
                    }
                }
                KeyAction::ResetCamera => q.reset_camera = true,
                KeyAction::Screenshot => q.screenshot = true,
                KeyAction::SaveMesh => q.save_mesh = true,
                KeyAction::Preset(n) => q.preset = Some(n),
            }
        }
        let dt = self.motion_last.elapsed().as_secs_f64().min(0.1);
        self.motion_last = Instant::now();
        if !m.is_idle() {
            if let Some((field, _, _)) = self.scene.field.as_ref() {
                let d = surface_distance(field, self.camera.eye);
                self.camera.navigation = Navigation::Fly;
                self.controls.navigation = Navigation::Fly;
                self.camera.fly(&m, dt, d, 0.5 * voxel_size(field));
                self.changed();
            }
        }
        q
    }

    /// One pass of egui: the panel on the left, the render in the rest, camera input on it.
    pub(super) fn run_ui(&mut self) -> (egui::FullOutput, panel::Requests) {
        let raw = self.gui.egui_state.take_egui_input(&self.window);
        let ctx = self.gui.egui_ctx.clone();
        let status = self.jobs.status();
        let working = status.stage.clone().map(|stage| {
            let secs = status
                .since
                .map(|t| t.elapsed().as_secs_f64())
                .unwrap_or(0.0);
            (stage, secs, status.fraction())
        });
        let file = self.scene.path.as_ref().map(|p| p.display().to_string());
        let fps = if self.presents.len() > 1 {
            let span = self
                .presents
                .back()
                .zip(self.presents.front())
                .map(|(b, f)| b.duration_since(*f).as_secs_f64())
                .unwrap_or(0.0);
            if span > 0.0 {
                (self.presents.len() - 1) as f64 / span
            } else {
                0.0
            }
        } else {
            0.0
        };
        let field_on_gpu = self.scene.field.as_ref().map(|(_, k, s)| {
            (
                *k,
                *s,
                self.renderer.as_ref().map(|r| r.field_bytes).unwrap_or(0),
            )
        });
        let on_screen = self.on_screen.map(|k| (k.quality, k.size));
        let view_size = self.view_px;
        let mut requests = panel::Requests::default();
        let mut controls = self.controls.clone();
        let improving = self.scene.improving;
        let texture = self.gui.display_texture;
        let uv = self.gui.display.uv();
        let has_image = self.on_screen.is_some();
        let mut view_rect = egui::Rect::NOTHING;
        let mut drag = (egui::Vec2::ZERO, egui::Vec2::ZERO, 0.0f32);
        let output = ctx.run_ui(raw, |ui| {
            // The panel reads the state in place (only `controls` is edited, as a copy).
            let readout = Readout {
                file: file.as_deref(),
                info: self.scene.info.as_deref(),
                device: &self.device_name,
                field_on_gpu,
                working: working.clone(),
                error: self.error.as_deref(),
                on_screen,
                pass_ms: &self.pass_ms,
                frame_stats: &self.frame_stats,
                fps,
                last_screenshot: self.last_screenshot.as_deref(),
                view_size,
                shown_labels: self.scene.label_set.as_ref(),
                labels: self.scene.labels.as_deref(),
                styled: Some(self.translucent_count())
                    .filter(|&n| n > 0)
                    .zip(self.scene.styled_seconds),
                bounds: self.scene.bounds,
                forward: self.camera.forward(),
                mesh: mesh_export::MeshReadout {
                    working: self.mesh_job.as_ref().map(mesh_export::MeshJob::status),
                    last: self.last_mesh.as_deref(),
                    labels: self.scene.labels.is_some(),
                    not_ready: self.mesh_not_ready(),
                },
            };
            egui::Panel::left("panel")
                .default_size(300.0)
                .show(ui, |ui| {
                    requests = panel::panel(ui, &mut controls, &readout);
                });
            egui::CentralPanel::no_frame().show(ui, |ui| {
                let rect = ui.max_rect();
                view_rect = rect;
                let response = ui.allocate_rect(rect, egui::Sense::click_and_drag());
                if has_image {
                    egui::Image::from_texture(egui::load::SizedTexture::new(texture, rect.size()))
                        .uv(uv)
                        .paint_at(ui, rect);
                } else {
                    ui.painter().text(
                        rect.center(),
                        egui::Align2::CENTER_CENTER,
                        "preparing the volume …",
                        egui::FontId::proportional(18.0),
                        egui::Color32::GRAY,
                    );
                }
                if improving && has_image {
                    ui.painter().text(
                        rect.left_top() + egui::vec2(10.0, 10.0),
                        egui::Align2::LEFT_TOP,
                        "smooth field on its way …",
                        egui::FontId::proportional(14.0),
                        egui::Color32::LIGHT_GRAY,
                    );
                }
                if response.dragged_by(egui::PointerButton::Primary) {
                    drag.0 += response.drag_delta();
                }
                if response.dragged_by(egui::PointerButton::Secondary)
                    || response.dragged_by(egui::PointerButton::Middle)
                {
                    drag.1 += response.drag_delta();
                }
                if response.hovered() {
                    drag.2 += ui.input(|i| i.smooth_scroll_delta.y);
                }
            });
        });
        // The panel's edits, then the keyboard (which may toggle the navigation or fly).
        self.controls = controls;
        let keys = self.keys(&ctx);
        requests.reset_camera |= keys.reset_camera;
        requests.screenshot |= keys.screenshot;
        requests.save_mesh |= keys.save_mesh;
        requests.preset = requests.preset.or(keys.preset);
        self.camera.navigation = self.controls.navigation;
        self.camera.fov_y_deg = self.controls.fov;
        let ppp = ctx.pixels_per_point();
        if view_rect.is_positive() {
            self.view_px = (
                ((view_rect.width() * ppp).round() as u32).max(1),
                ((view_rect.height() * ppp).round() as u32).max(1),
            );
        }
        let surface = self
            .scene
            .field
            .as_ref()
            .map(|(f, _, _)| surface_distance(f, self.camera.eye))
            .unwrap_or(1.0);
        if drag.0 != egui::Vec2::ZERO {
            self.camera.drag(drag.0.x as f64, drag.0.y as f64);
            self.changed();
        }
        if drag.1 != egui::Vec2::ZERO {
            self.camera
                .pan(drag.1.x as f64, drag.1.y as f64, view_rect.height() as f64);
            self.changed();
        }
        if drag.2 != 0.0 {
            self.camera.zoom(drag.2 as f64 / 50.0, surface);
            self.changed();
        }
        (output, requests)
    }

    pub(super) fn handle_requests(&mut self, q: panel::Requests) -> Result<()> {
        if q.changed {
            self.changed();
        }
        if q.refield {
            self.refield();
        }
        if q.reset_camera {
            // Re-framed, as the up axis or the field of view may have changed.
            if self.scene.bounds.is_some() {
                self.home_camera();
                self.changed();
            }
        }
        if let Some(i) = q.preset {
            self.preset(i);
        }
        if let Some(p) = q.open {
            self.open(PathBuf::from(p));
        }
        if let Some(set) = q.labels {
            self.show_labels(set);
        }
        if let Some((i, rgb)) = q.label_edits.colour {
            self.recolour(i, rgb)?;
        }
        if q.label_edits.opacity {
            self.restyle_if_split_changed();
        }
        if q.save_mesh && self.mesh_job.is_none() {
            match self.mesh_not_ready() {
                None => self.start_mesh_save(),
                Some(why) => self.last_mesh = Some(format!("mesh not saved: {why}")),
            }
        }
        if q.screenshot {
            if let Err(e) = self.save_screenshot() {
                self.last_screenshot = Some(format!("screenshot failed: {e}"));
            }
        }
        Ok(())
    }
}
