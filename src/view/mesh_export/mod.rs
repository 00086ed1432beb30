//! The panel's "save mesh": the surface shown, or a mesh per visible label, written as PLY, STL
//! or OBJ (`crate::mesh`) under a new name in the working directory, never replacing a file. It
//! runs on a thread of its own beside the preprocessing jobs, which a save neither waits for nor
//! makes stale; closing the window cancels it.

use crate::field::{Field, FieldKind, FieldLabels};
use crate::mesh::{
    label_mesh_path, write_mesh, DecimateTo, MeshFormat, MeshOptions, MeshSource,
    DEFAULT_MAX_ERROR_VOXELS,
};
use crate::progress::Progress;
use crate::scene::LabelOpacity;
use egui::Ui;
use glam::DMat4;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::Instant;

pub struct MeshRequest {
    pub source: MeshSource,
    pub format: MeshFormat,
    /// Refined, clipped (the planes on screen) and simplified so; meshes per label are
    /// neither clipped nor simplified.
    pub options: MeshOptions,
    /// The files are `STEM-N.EXT` (a mesh per label: `STEM-N_VALUE.EXT`) for the first N that
    /// names no existing file.
    pub stem: PathBuf,
}

/// What a save wrote.
#[derive(Debug, Clone)]
pub struct MeshSaved {
    pub files: Vec<PathBuf>,
    pub triangles: usize,
    /// What the simplification did, when the save simplified.
    pub simplified: Option<Simplified>,
    pub seconds: f64,
}

/// A save's simplification: the triangles before it and the count asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Simplified {
    pub before: usize,
    pub asked: usize,
}

impl MeshSaved {
    /// One line for the panel.
    pub fn summary(&self) -> String {
        let first = self.files.first().map(|p| p.display().to_string());
        match (self.files.len(), first) {
            (1, Some(f)) => format!(
                "saved {f}: {} triangles{} in {:.1} s",
                self.triangles,
                self.simplified.map_or(String::new(), |s| {
                    let bound = if self.triangles > s.asked {
                        format!(
                            ": fewer would move the surface over {DEFAULT_MAX_ERROR_VOXELS} voxel"
                        )
                    } else {
                        String::new()
                    };
                    format!(" (simplified from {}{bound})", s.before)
                }),
                self.seconds
            ),
            (n, Some(f)) => format!(
                "saved {n} label meshes ({f}, …): {} triangles in {:.1} s",
                self.triangles, self.seconds
            ),
            (_, None) => "no mesh written".to_string(),
        }
    }
}

/// Mesh `req.source` and write it (see [`MeshRequest::stem`]). Errors are one line.
pub fn save_mesh(req: &MeshRequest, progress: &dyn Progress) -> Result<MeshSaved, String> {
    let t = Instant::now();
    let meshes = req
        .source
        .meshes(&req.options, progress)
        .map_err(|e| e.to_string())?;
    let values: Vec<i64> = meshes.iter().filter_map(|m| m.value).collect();
    let base = free_base(&req.stem, req.format.extension(), &values);
    let mut files = Vec::with_capacity(meshes.len());
    for m in &meshes {
        let path = m
            .value
            .map_or_else(|| base.clone(), |v| label_mesh_path(&base, v));
        write_mesh(&path, &m.mesh).map_err(|e| format!("{e:#}"))?;
        files.push(path);
    }
    Ok(MeshSaved {
        files,
        triangles: meshes.iter().map(|m| m.mesh.triangles.len()).sum(),
        simplified: meshes
            .iter()
            .find_map(|m| m.decimation)
            .zip(req.options.decimate)
            .map(|(d, to)| Simplified {
                before: d.before,
                asked: to.target,
            }),
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// `STEM-N.EXT` for the first N such that neither it nor any of its label files
/// (`STEM-N_VALUE.EXT` for each of `values`) exists.
fn free_base(stem: &Path, ext: &str, values: &[i64]) -> PathBuf {
    let named = |n: u64| {
        let mut name = stem.as_os_str().to_owned();
        name.push(format!("-{n}.{ext}"));
        PathBuf::from(name)
    };
    (1..)
        .map(named)
        .find(|base| {
            let taken = if values.is_empty() {
                base.exists()
            } else {
                values.iter().any(|&v| label_mesh_path(base, v).exists())
            };
            !taken
        })
        .unwrap_or_else(|| named(0))
}

/// The stem of the files saved from `input` (`brain.nii.gz` → `brain-mesh`), in the working
/// directory.
pub fn stem_for(input: Option<&Path>) -> PathBuf {
    let name = input
        .and_then(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .and_then(|n| n.split('.').next().map(str::to_string))
        .filter(|n| !n.is_empty())
        .unwrap_or_else(|| "tricast".to_string());
    PathBuf::from(format!("{name}-mesh"))
}

/// A save running on its own thread.
pub struct MeshJob {
    receiver: Receiver<Result<MeshSaved, String>>,
    progress: Arc<JobProgress>,
    since: Instant,
}

#[derive(Default)]
struct JobProgress {
    cancel: AtomicBool,
    stage: Mutex<String>,
}

impl Progress for JobProgress {
    fn stage(&self, name: &str, _total: u64) {
        if let Ok(mut s) = self.stage.lock() {
            *s = name.to_string();
        }
    }
    fn advance(&self, _n: u64) {}
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

impl MeshJob {
    pub fn start(req: MeshRequest) -> MeshJob {
        let (sender, receiver) = channel();
        let progress = Arc::new(JobProgress::default());
        let p = progress.clone();
        std::thread::spawn(move || {
            // The receiver is gone when the window closed: nothing to report to.
            let _ = sender.send(save_mesh(&req, p.as_ref()));
        });
        MeshJob {
            receiver,
            progress,
            since: Instant::now(),
        }
    }

    /// The save's outcome once it is done.
    pub fn poll(&self) -> Option<Result<MeshSaved, String>> {
        match self.receiver.try_recv() {
            Ok(r) => Some(r),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => Some(Err("the mesh thread stopped".to_string())),
        }
    }

    /// What it is doing, for the panel.
    pub fn status(&self) -> String {
        let stage = self
            .progress
            .stage
            .lock()
            .map(|s| s.clone())
            .unwrap_or_default();
        let stage = if stage.is_empty() { "meshing" } else { &stage };
        format!("{stage} … {:.1} s", self.since.elapsed().as_secs_f64())
    }
}

impl Drop for MeshJob {
    fn drop(&mut self) {
        self.progress.cancel.store(true, Ordering::Relaxed);
    }
}

/// The panel's mesh settings.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshControls {
    pub format: MeshFormat,
    /// A mesh per visible label instead of one of their union.
    pub each_label: bool,
    /// Simplify the mesh (of one surface) to at most `triangles`.
    pub decimate: bool,
    pub triangles: usize,
}

impl Default for MeshControls {
    fn default() -> Self {
        MeshControls {
            format: MeshFormat::Ply,
            each_label: false,
            decimate: false,
            triangles: 100_000,
        }
    }
}

impl MeshControls {
    /// The simplification asked for, when one is.
    pub fn decimation(&self) -> Option<DecimateTo> {
        self.decimate.then_some(DecimateTo {
            target: self.triangles,
            max_error_voxels: DEFAULT_MAX_ERROR_VOXELS,
        })
    }
}

/// What the mesh section shows.
pub struct MeshReadout<'a> {
    /// The running save's status.
    pub working: Option<String>,
    /// The last save's outcome.
    pub last: Option<&'a str>,
    /// Labels are shown (a mesh per label is possible).
    pub labels: bool,
    /// Why nothing can be saved now, if so.
    pub not_ready: Option<&'static str>,
}

/// The mesh section of the panel; true when "save mesh" was clicked.
pub fn mesh_section(ui: &mut Ui, c: &mut MeshControls, r: &MeshReadout) -> bool {
    ui.label("Mesh of the surface (in the working directory)");
    let mut save = false;
    ui.horizontal(|ui| {
        egui::ComboBox::from_id_salt("mesh format")
            .selected_text(c.format.extension())
            .show_ui(ui, |ui| {
                for f in MeshFormat::ALL {
                    ui.selectable_value(&mut c.format, f, f.extension());
                }
            });
        ui.add_enabled(
            r.labels,
            egui::Checkbox::new(&mut c.each_label, "one per label"),
        );
        let ready = r.not_ready.is_none() && r.working.is_none();
        let button = ui.add_enabled(ready, egui::Button::new("save mesh"));
        save = button.clicked();
        if let Some(why) = r.not_ready {
            button.on_disabled_hover_text(why);
        }
    });
    ui.horizontal(|ui| {
        let one_surface = !(r.labels && c.each_label);
        ui.add_enabled(
            one_surface,
            egui::Checkbox::new(&mut c.decimate, "simplify to"),
        )
        .on_hover_text(format!(
            "meshoptimizer's edge collapses, at most {DEFAULT_MAX_ERROR_VOXELS} voxel from the surface (not for meshes per label)"
        ));
        ui.add_enabled(
            c.decimate && one_surface,
            egui::DragValue::new(&mut c.triangles)
                .range(100..=100_000_000)
                .speed(1000.0)
                .suffix(" triangles"),
        );
    });
    if let Some(w) = &r.working {
        ui.horizontal(|ui| {
            ui.spinner();
            ui.label(w);
        });
    } else if let Some(last) = r.last {
        ui.label(last);
    }
    save
}

/// What the viewer shows, for a save to mesh.
pub struct OnScreen<'a> {
    /// The field on the GPU and its kind (`None` when every visible label is translucent).
    pub field: Option<(&'a Arc<Field>, FieldKind)>,
    pub labels: Option<&'a FieldLabels>,
    /// The labels' opacity the fields were made for.
    pub styled: &'a LabelOpacity,
    /// The mask's index → world.
    pub affine: DMat4,
}

impl OnScreen<'_> {
    /// The surface on screen: the field's, or with labels shown, the visible labels' (their
    /// union, or one mesh each), in fields of the kind on screen (`kind` without one).
    pub fn mesh_source(&self, each_label: bool, kind: FieldKind) -> Result<MeshSource, String> {
        let kind = self.field.map_or(kind, |(_, k)| k);
        let affine = self.affine;
        let visible = match self.labels {
            None => None,
            Some(l) if l.origin != [0; 3] => {
                return Err("the labels shown are a box of the volume's".to_string())
            }
            Some(l) => {
                let hidden: Vec<u16> = (1..l.map.values.len())
                    .filter(|&i| self.styled.of(l.map.values[i]) <= 0.0)
                    .map(|i| i as u16)
                    .collect();
                Some(if hidden.is_empty() {
                    l.map.clone()
                } else {
                    l.map.without(&hidden)
                })
            }
        };
        Ok(match visible {
            Some(map) if each_label => MeshSource::EachLabel { map, affine, kind },
            Some(map) if !self.styled.all_opaque() => MeshSource::Union { map, affine, kind },
            _ => MeshSource::Field(self.field.ok_or("no surface shown")?.0.clone()),
        })
    }
}

impl super::Running {
    /// Why no mesh can be saved now, if so.
    pub(super) fn mesh_not_ready(&self) -> Option<&'static str> {
        let sc = &self.scene;
        if sc.improving {
            Some("the final field is still being computed")
        } else if sc.mask.is_none() || (sc.field.is_none() && sc.labels.is_none()) {
            Some("no surface shown")
        } else {
            None
        }
    }

    /// Start saving what the panel asks for (its outcome on the panel once done).
    pub(super) fn start_mesh_save(&mut self) {
        match self.mesh_request() {
            Ok(req) => self.mesh_job = Some(MeshJob::start(req)),
            Err(e) => self.last_mesh = Some(format!("mesh not saved: {e}")),
        }
    }

    fn mesh_request(&self) -> Result<MeshRequest, String> {
        let sc = &self.scene;
        let shown = OnScreen {
            field: sc.field.as_ref().map(|(f, k, _)| (f, *k)),
            labels: sc.labels.as_deref(),
            styled: &sc.styled,
            affine: sc.mask.as_ref().ok_or("no volume open")?.affine,
        };
        let source =
            shown.mesh_source(self.controls.mesh.each_label, self.controls.field_kind())?;
        // Meshes per label are whole labels, not simplified (the panel greys the choice out).
        let options = match source {
            MeshSource::EachLabel { .. } => MeshOptions::default(),
            _ => MeshOptions {
                clip: super::clip_panel::planes(&self.controls.clip),
                decimate: self.controls.mesh.decimation(),
                ..MeshOptions::default()
            },
        };
        Ok(MeshRequest {
            source,
            format: self.controls.mesh.format,
            options,
            stem: stem_for(sc.path.as_deref()),
        })
    }

    /// Pick up a finished save.
    pub(super) fn poll_mesh_save(&mut self) {
        let Some(outcome) = self.mesh_job.as_ref().and_then(MeshJob::poll) else {
            return;
        };
        self.mesh_job = None;
        let line = match outcome {
            Ok(saved) => saved.summary(),
            Err(e) => format!("mesh not saved: {e}"),
        };
        eprintln!("{line}");
        self.last_mesh = Some(line);
    }
}

#[cfg(test)]
mod tests;
