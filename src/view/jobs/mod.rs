//! Loading and preprocessing off the event loop: each request runs on its own thread and
//! reports back through a channel; a newer request makes older ones stale (their results are
//! dropped, and the library's long loops stop through [`crate::progress::Progress::cancelled`]).

use crate::cpu::composite::Translucency;
use crate::field::edit::VoxelBox;
use crate::field::gpu_layout::BrickLayout;
use crate::field::label_layers::LayerCache;
use crate::field::store;
use crate::field::{pad_mask, Field, FieldKind, FieldLabels, PAD};
use crate::scene::LabelOpacity;
use crate::volume::{ColourTable, LabelSet, Mask, MaskRule, VolumeInfo};
use glam::{DMat4, DVec3};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// A field ready to upload, with its brick layout.
pub struct Prepared {
    pub field: Arc<Field>,
    pub layout: BrickLayout,
    pub seconds: f64,
}

pub enum Event {
    /// A file was read and masked.
    Opened {
        path: PathBuf,
        info: Box<VolumeInfo>,
        mask: Arc<Mask>,
        /// The label map and colours, when the volume is shown as labels.
        labels: Option<Arc<FieldLabels>>,
        /// The open file read again after it changed (the view keeps its camera).
        reloaded: bool,
    },
    /// A field of `kind` is ready. `last` is false when a better one follows (the fast field
    /// shown while the smooth one is computed).
    Field {
        kind: FieldKind,
        prepared: Box<Prepared>,
        last: bool,
    },
    /// The labels restyled by opacity (`Jobs::restyle`, or a file opened with translucent
    /// labels): the opaque labels' field and labels (`None` when every visible label is
    /// translucent) and the translucent layers (`None` when none is).
    Styled {
        kind: FieldKind,
        opaque: Option<(Box<Prepared>, Arc<FieldLabels>)>,
        translucency: Option<Box<Translucency>>,
        /// World bounds of every visible label's surface.
        bounds: (DVec3, DVec3),
        seconds: f64,
        /// How many of the translucent labels' fields were made (the others were made by a
        /// restyle before: `LayerCache`).
        layers_made: usize,
        /// False when a better field follows (the fast field shown first).
        last: bool,
    },
    Failed(String),
}

/// What is being worked on, for the panel.
#[derive(Debug, Clone, Default)]
pub struct Status {
    pub stage: Option<String>,
    pub since: Option<Instant>,
    /// Units of the stage done and its total (0: unknown).
    pub done: u64,
    pub total: u64,
}

impl Status {
    /// Share of the current stage done, when its total is known.
    pub fn fraction(&self) -> Option<f64> {
        (self.total > 0).then(|| (self.done as f64 / self.total as f64).min(1.0))
    }
}

pub struct Jobs {
    generation: Arc<AtomicU64>,
    sender: Sender<(u64, Event)>,
    receiver: Receiver<(u64, Event)>,
    status: Arc<Mutex<Status>>,
    /// Requests still running.
    running: Arc<AtomicU64>,
    /// The translucent labels' fields made so far, for the next restyle.
    layer_cache: Arc<Mutex<LayerCache>>,
}

impl Default for Jobs {
    fn default() -> Self {
        Self::new()
    }
}

/// Longest wait (seconds) for the smooth field before something is shown: beyond it the gray
impl Jobs {
    pub fn new() -> Jobs {
        let (sender, receiver) = channel();
        Jobs {
            generation: Arc::new(AtomicU64::new(0)),
            sender,
            receiver,
            status: Arc::new(Mutex::new(Status::default())),
            running: Arc::new(AtomicU64::new(0)),
            layer_cache: Arc::default(),
        }
    }

    pub fn status(&self) -> Status {
        self.status.lock().map(|s| s.clone()).unwrap_or_default()
    }

    pub fn busy(&self) -> bool {
        self.running.load(Ordering::SeqCst) > 0
    }

    /// Make every running request stale (on close, or before a new request).
    pub fn cancel(&self) -> u64 {
        self.generation.fetch_add(1, Ordering::SeqCst) + 1
    }

    /// Events of the current generation that arrived since the last call.
    pub fn poll(&self) -> Vec<Event> {
        let current = self.generation.load(Ordering::SeqCst);
        self.receiver
            .try_iter()
            .filter(|(g, _)| *g == current)
            .map(|(_, e)| e)
            .collect()
    }

    fn spawn(&self, work: impl FnOnce(&Worker) -> Result<(), String> + Send + 'static) {
        let generation = self.cancel();
        let worker = Worker {
            generation,
            current: self.generation.clone(),
            sender: self.sender.clone(),
            status: self.status.clone(),
            layer_cache: self.layer_cache.clone(),
        };
        let running = self.running.clone();
        running.fetch_add(1, Ordering::SeqCst);
        std::thread::spawn(move || {
            if let Err(e) = work(&worker) {
                if !worker.stale() {
                    worker.send(Event::Failed(e));
                }
            }
            if !worker.stale() {
                worker.set_stage(None, 0);
            }
            running.fetch_sub(1, Ordering::SeqCst);
        });
    }

    /// Read `path`, mask it with `rule` (or make the union of `labels`, each coloured), then
    /// preprocess `kind` (after a quick preview field).
    /// A store (`tricast preprocess`) shows its own field at once, whatever `kind` says; its
    /// mask gives the other fields.
    pub fn open(&self, path: PathBuf, rule: MaskRule, labels: Option<LabelSet>, kind: FieldKind) {
        self.open_selection(path, ViewSelection::opaque(rule, labels), kind);
    }

    /// [`Jobs::open`] with an opacity per label: with `selection.opacity` not all opaque
    /// (labels only), the labels are styled as [`Jobs::restyle`] does.
    pub fn open_selection(&self, path: PathBuf, selection: ViewSelection, kind: FieldKind) {
        self.spawn(move |w| {
            if store::is_store(&path) {
                return open_store(w, path, false);
            }
            let read = read_mask(w, &path, &selection, kind)?;
            let mask = read.mask.clone();
            let labels = read.labels.clone();
            w.send(read.opened(path, false));
            w.check()?;
            prepare_selection(w, &mask, labels.as_deref(), &selection.opacity, kind)
        });
    }

    /// Preprocess the shown labels styled by `opacity`: the opaque ones' union field and a
    /// field per translucent label (`labels`: every shown label, on the grid of `affine`).
    pub fn restyle(
        &self,
        labels: Arc<FieldLabels>,
        affine: DMat4,
        opacity: LabelOpacity,
        kind: FieldKind,
    ) {
        self.spawn(move |w| prepare_styled(w, &labels, affine, &opacity, kind));
    }

    /// Read `path` again after it changed on disk (`tricast view --watch`). When the new mask
    /// is on the grid of what is `shown` (and labelled as it is), only the box where the masks
    /// differ is recomputed (`Field::update_region`, the smooth field in a window around it),
    /// and new labels come with it; otherwise the file is preprocessed as on opening. Nothing
    /// is sent when neither the mask nor the labels changed.
    pub fn reload(
        &self,
        path: PathBuf,
        rule: MaskRule,
        labels: Option<LabelSet>,
        kind: FieldKind,
        shown: Option<Shown>,
    ) {
        self.reload_selection(path, ViewSelection::opaque(rule, labels), kind, shown);
    }

    /// [`Jobs::reload`] with an opacity per label: translucent labels are preprocessed again
    /// whole.
    pub fn reload_selection(
        &self,
        path: PathBuf,
        selection: ViewSelection,
        kind: FieldKind,
        shown: Option<Shown>,
    ) {
        self.spawn(move |w| {
            if store::is_store(&path) {
                // A store rewritten is opened again whole: its field is ready.
                return open_store(w, path, true);
            }
            let read = read_mask(w, &path, &selection, kind)?;
            let styled = !selection.opacity.all_opaque() && read.labels.is_some();
            let local = shown.filter(|s| {
                !styled
                    && s.labels.is_some() == read.labels.is_some()
                    && s.mask.dims == read.mask.dims
                    && s.mask.affine == read.mask.affine
                    && s.field.kind == kind
            });
            let Some(shown) = local else {
                let mask = read.mask.clone();
                let labels = read.labels.clone();
                w.send(read.opened(path, true));
                w.check()?;
                return prepare_selection(w, &mask, labels.as_deref(), &selection.opacity, kind);
            };
            let mask_box = shown.mask.differing_box(&read.mask);
            let relabelled = match (&shown.labels, &read.labels) {
                (Some(a), Some(b)) => a.map.index != b.map.index || a.map.values != b.map.values,
                _ => false,
            };
            if mask_box.is_none() && !relabelled {
                return Ok(());
            }
            let t = Instant::now();
            w.set_stage(Some("updating the field".into()), 0);
            let stale = |_| "superseded".to_string();
            let field = match mask_box {
                None => shown.field,
                Some((lo, hi)) => {
                    let mut field = (*shown.field).clone();
                    let changed = VoxelBox {
                        lo: lo.map(|x| x + PAD),
                        hi: hi.map(|x| x + PAD),
                    };
                    field
                        .update_region(&pad_mask(&read.mask, PAD), changed, w)
                        .map_err(stale)?;
                    if field.inside_bounds_world().is_none() {
                        return Err(
                            "the changed file leaves no surface: still showing the one before"
                                .into(),
                        );
                    }
                    Arc::new(field)
                }
            };
            let layout = BrickLayout::new_with(&field, w).map_err(stale)?;
            w.send(read.opened(path, true));
            w.send(Event::Field {
                kind,
                prepared: Box::new(Prepared {
                    field,
                    layout,
                    seconds: t.elapsed().as_secs_f64(),
                }),
                last: true,
            });
            Ok(())
        });
    }

    /// Preprocess a new field of the open mask.
    pub fn field(&self, mask: Arc<Mask>, kind: FieldKind, preview_first: bool) {
        self.spawn(move |w| {
            if preview_first {
                prepare_fields(w, &mask, kind)
            } else {
                let p = prepare(w, &mask, kind)?;
                w.send(Event::Field {
                    kind,
                    prepared: Box::new(p),
                    last: true,
                });
                Ok(())
            }
        });
    }
}

/// What the viewer reads from a file: the mask rule, or the labels shown with their opacity.
#[derive(Debug, Clone, Default)]
pub struct ViewSelection {
    pub rule: MaskRule,
    pub labels: Option<LabelSet>,
    /// The labels' colours (those it lacks get the default palette).
    pub colours: Option<ColourTable>,
    pub opacity: LabelOpacity,
}

impl ViewSelection {
    /// Every label (or the rule's mask) opaque.
    pub fn opaque(rule: MaskRule, labels: Option<LabelSet>) -> ViewSelection {
        ViewSelection {
            rule,
            labels,
            colours: None,
            opacity: LabelOpacity::default(),
        }
    }
}

/// What the view shows, for a reload to compare with: the mask, its final field and labels.
pub struct Shown {
    pub mask: Arc<Mask>,
    pub field: Arc<Field>,
    pub labels: Option<Arc<FieldLabels>>,
}

mod work;

use work::{
    open_store, prepare, prepare_fields, prepare_selection, prepare_styled, read_mask, Worker,
};

#[cfg(test)]
mod tests;
