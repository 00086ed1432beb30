//! Loading and preprocessing off the event loop: each request runs on its own thread and
//! reports back through a channel; a newer request makes older ones stale (their results are
//! dropped, and the library's long loops stop through [`Progress::cancelled`]).

use crate::cpu::composite::Translucency;
use crate::field::edit::VoxelBox;
use crate::field::gpu_layout::BrickLayout;
use crate::field::label_layers::{check_layers, LayerCache};
use crate::field::store;
use crate::field::{memory, pad_mask, Field, FieldKind, FieldLabels, PAD};
use crate::progress::Progress;
use crate::render::Shading;
use crate::scene::{select_by_opacity, LabelOpacity, Selected};
use crate::volume::{self, ColourTable, LabelSet, Mask, MaskRule, Volume, VolumeInfo, Voxels};
use glam::{DMat4, DVec3};
use std::path::{Path, PathBuf};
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
/// field (a second or less) is shown first.
const PREVIEW_AFTER_SECONDS: f64 = 2.0;

/// The cheap field shown first when `kind` would take long to compute for `mask` on `threads`
/// cores.
fn preview_kind(kind: FieldKind, mask: &Mask, threads: usize) -> Option<FieldKind> {
    match kind {
        FieldKind::Smooth { .. } => {
            let surface = crate::field::memory::surface_voxels(mask);
            (crate::field::smooth::expected_seconds(surface, threads) > PREVIEW_AFTER_SECONDS)
                .then(FieldKind::default)
        }
        _ => None,
    }
}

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

/// A volume read and masked.
struct ReadMask {
    info: Box<VolumeInfo>,
    mask: Arc<Mask>,
    labels: Option<Arc<FieldLabels>>,
}

impl ReadMask {
    fn opened(self, path: PathBuf, reloaded: bool) -> Event {
        Event::Opened {
            path,
            info: self.info,
            mask: self.mask,
            labels: self.labels,
            reloaded,
        }
    }
}

/// Read `path` and mask it with `rule` (or make the union of `labels`, each coloured).
fn read_mask(
    w: &Worker,
    path: &Path,
    selection: &ViewSelection,
    kind: FieldKind,
) -> Result<ReadMask, String> {
    let (rule, labels) = (selection.rule, selection.labels.as_ref());
    let labelled = labels.is_some();
    w.set_stage(Some(format!("reading {}", path.display())), 0);
    // Refuse what cannot be preprocessed in memory before the reader allocates it.
    let vol = volume::load_with(
        path,
        move |dims, item| memory::check_preprocessing(dims, item, kind, labelled, None),
        w,
    )
    .map_err(|e| e.to_string())?;
    w.check()?;
    w.set_stage(Some("masking".into()), 0);
    let info = Box::new(VolumeInfo::of(&vol, rule));
    let (mask, labels) = match labels {
        None => (vol.mask(rule).map_err(|e| e.to_string())?, None),
        Some(set) => {
            let map = vol.label_map(set).map_err(|e| e.to_string())?;
            let mask = map.mask(vol.affine);
            let colours =
                volume::palette_for(&map, selection.colours.as_ref(), Shading::default().colour);
            let labels = FieldLabels::new(map, colours)?;
            (mask, Some(Arc::new(labels)))
        }
    };
    Ok(ReadMask {
        info,
        mask: Arc::new(mask),
        labels,
    })
}

/// Send a store's mask and field.
fn open_store(w: &Worker, path: PathBuf, reloaded: bool) -> Result<(), String> {
    let (read, prepared) = read_store(w, &path)?;
    w.send(read.opened(path, reloaded));
    w.send(Event::Field {
        kind: prepared.field.kind,
        prepared: Box::new(prepared),
        last: true,
    });
    Ok(())
}

/// Open a store with its mask; the info is the mask's (or the label values').
fn read_store(w: &Worker, path: &Path) -> Result<(ReadMask, Prepared), String> {
    let t = Instant::now();
    let stored = store::open(path, true, w).map_err(|e| e.to_string())?;
    let Some(mask) = stored.mask else {
        return Err(format!("{}: the store gave no mask", path.display()));
    };
    w.check()?;
    let voxels = match &stored.labels {
        None => Voxels::U8(mask.inside.iter().map(|&b| u8::from(b)).collect()),
        Some(l) => Voxels::I32(
            l.map
                .index
                .iter()
                .map(|&i| i32::try_from(l.map.value_of(i)).unwrap_or(i32::MAX))
                .collect(),
        ),
    };
    let vol = Volume::from_voxels(mask.dims, voxels, mask.affine, path.to_path_buf())
        .map_err(|e| e.to_string())?;
    let info = Box::new(VolumeInfo::of(&vol, MaskRule::NonZero));
    drop(vol);
    let stale = |_| "superseded".to_string();
    let layout = BrickLayout::new_with(&stored.field, w).map_err(stale)?;
    let read = ReadMask {
        info,
        mask: Arc::new(mask),
        labels: stored.labels.map(Arc::new),
    };
    let prepared = Prepared {
        field: Arc::new(stored.field),
        layout,
        seconds: t.elapsed().as_secs_f64(),
    };
    Ok((read, prepared))
}

fn prepare_fields(w: &Worker, mask: &Mask, kind: FieldKind) -> Result<(), String> {
    if let Some(preview) = preview_kind(kind, mask, rayon::current_num_threads()) {
        let p = prepare(w, mask, preview)?;
        w.send(Event::Field {
            kind: preview,
            prepared: Box::new(p),
            last: false,
        });
    }
    let p = prepare(w, mask, kind)?;
    w.send(Event::Field {
        kind,
        prepared: Box::new(p),
        last: true,
    });
    Ok(())
}

/// The fields of a mask just read: styled by `opacity` when its labels have translucent or
/// hidden ones, else the mask's own (after a preview field when `kind` takes long).
fn prepare_selection(
    w: &Worker,
    mask: &Mask,
    labels: Option<&FieldLabels>,
    opacity: &LabelOpacity,
    kind: FieldKind,
) -> Result<(), String> {
    match labels {
        Some(labels) if !opacity.all_opaque() => {
            prepare_styled(w, labels, mask.affine, opacity, kind)
        }
        _ => prepare_fields(w, mask, kind),
    }
}

/// The opaque labels' union field and a field per translucent label, sent as one
/// [`Event::Styled`]; after a preview of the fast field's when `kind` would keep the picture
/// waiting long (as [`prepare_fields`] does).
fn prepare_styled(
    w: &Worker,
    labels: &FieldLabels,
    affine: DMat4,
    opacity: &LabelOpacity,
    kind: FieldKind,
) -> Result<(), String> {
    w.set_stage(Some("styling the labels".into()), 0);
    let selected = select_by_opacity(labels.map.clone(), affine, labels.colours.clone(), opacity)?;
    w.check()?;
    // The labels whose fields a restyle before made need none now: the preview is for what
    // is left to make.
    let layers_ready = selected.translucent.as_ref().is_none_or(|t| {
        w.layer_cache
            .lock()
            .is_ok_and(|c| c.holds(&t.map, t.affine, &t.labels, kind))
    });
    let visible = match &selected.translucent {
        Some(t) if !layers_ready => t.map.mask(t.affine),
        _ => selected.mask.clone(),
    };
    if let Some(preview) = preview_kind(kind, &visible, rayon::current_num_threads()) {
        w.send(styled(w, &selected, preview, false)?);
    }
    w.send(styled(w, &selected, kind, true)?);
    Ok(())
}

/// The [`Event::Styled`] of `selected` with fields of `kind` (`last`: no better one follows).
fn styled(w: &Worker, selected: &Selected, kind: FieldKind, last: bool) -> Result<Event, String> {
    let t = Instant::now();
    let stale = |_| "superseded".to_string();
    let mut layers_made = 0;
    let translucency = match &selected.translucent {
        None => None,
        Some(t) => Some(Box::new(Translucency::new({
            check_layers(&t.map, &t.labels, kind)?;
            let (layers, made) = LayerCache::label_layers(
                &w.layer_cache,
                t.map.clone(),
                t.affine,
                &t.labels,
                kind,
                w,
            )
            .map_err(stale)?;
            layers_made = made;
            layers
        }))),
    };
    let opaque = match &selected.labels {
        Some(l) if selected.mask.inside.iter().any(|&v| v) => Some((
            Box::new(prepare(w, &selected.mask, kind)?),
            Arc::new(l.clone()),
        )),
        _ => None,
    };
    let bounds = opaque
        .iter()
        .filter_map(|(p, _)| p.field.inside_bounds_world())
        .chain(translucency.as_ref().and_then(|t| t.bounds_world()))
        .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
        .ok_or_else(|| {
            format!(
                "the shown labels have no surface left after preprocessing the {} field",
                kind.name()
            )
        })?;
    Ok(Event::Styled {
        kind,
        opaque,
        translucency,
        bounds,
        seconds: t.elapsed().as_secs_f64(),
        layers_made,
        last,
    })
}

fn prepare(w: &Worker, mask: &Mask, kind: FieldKind) -> Result<Prepared, String> {
    w.check()?;
    let t = Instant::now();
    let surface = memory::surface_voxels(mask);
    memory::check_preprocessing(mask.dims, 1, kind, false, Some(surface))?;
    let stale = |_| "superseded".to_string();
    let field = Field::from_mask_with(mask, kind, w).map_err(stale)?;
    if field.inside_bounds_world().is_none() {
        return Err(format!(
            "the mask has no surface left after preprocessing the {} field (only isolated voxels?)",
            kind.name()
        ));
    }
    let layout = BrickLayout::new_with(&field, w).map_err(stale)?;
    Ok(Prepared {
        field: Arc::new(field),
        layout,
        seconds: t.elapsed().as_secs_f64(),
    })
}

struct Worker {
    generation: u64,
    current: Arc<AtomicU64>,
    sender: Sender<(u64, Event)>,
    status: Arc<Mutex<Status>>,
    layer_cache: Arc<Mutex<LayerCache>>,
}

impl Worker {
    fn stale(&self) -> bool {
        self.current.load(Ordering::SeqCst) != self.generation
    }

    fn check(&self) -> Result<(), String> {
        if self.stale() {
            Err("superseded".into())
        } else {
            Ok(())
        }
    }

    fn send(&self, e: Event) {
        // The viewer may have closed: nothing to do then.
        let _ = self.sender.send((self.generation, e));
    }

    fn set_stage(&self, stage: Option<String>, total: u64) {
        if let Ok(mut s) = self.status.lock() {
            s.since = stage.as_ref().map(|_| Instant::now());
            s.stage = stage;
            s.done = 0;
            s.total = total;
        }
    }
}

/// The library's long loops report to the panel's status and stop once the request is stale.
impl Progress for Worker {
    fn stage(&self, name: &str, total: u64) {
        if !self.stale() {
            self.set_stage(Some(name.to_string()), total);
        }
    }
    fn advance(&self, n: u64) {
        if self.stale() {
            return;
        }
        if let Ok(mut s) = self.status.lock() {
            s.done += n;
        }
    }
    fn cancelled(&self) -> bool {
        self.stale()
    }
}

#[cfg(test)]
mod tests;
