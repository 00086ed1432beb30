//! What each job does on its worker thread: read a file or a store and mask it, preprocess
//! its fields (a preview first where the smooth one would take long), the labels' fields by
//! opacity; and the [`Worker`] a job reports through and checks for staleness with.

use super::{Event, Prepared, Status, ViewSelection};
use crate::cpu::composite::Translucency;
use crate::field::gpu_layout::BrickLayout;
use crate::field::label_layers::{check_layers, LayerCache};
use crate::field::store;
use crate::field::{memory, Field, FieldKind, FieldLabels};
use crate::progress::Progress;
use crate::render::Shading;
use crate::scene::{select_by_opacity, LabelOpacity, Selected};
use crate::volume::{self, Mask, MaskRule, Volume, VolumeInfo, Voxels};
use glam::DMat4;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// field (a second or less) is shown first.
const PREVIEW_AFTER_SECONDS: f64 = 2.0;

/// The cheap field shown first when `kind` would take long to compute for `mask` on `threads`
/// cores.
pub(super) fn preview_kind(kind: FieldKind, mask: &Mask, threads: usize) -> Option<FieldKind> {
    match kind {
        FieldKind::Smooth { .. } => {
            let surface = crate::field::memory::surface_voxels(mask);
            (crate::field::smooth::expected_seconds(surface, threads) > PREVIEW_AFTER_SECONDS)
                .then(FieldKind::default)
        }
        _ => None,
    }
}

/// A volume read and masked.
pub(super) struct ReadMask {
    pub(super) info: Box<VolumeInfo>,
    pub(super) mask: Arc<Mask>,
    pub(super) labels: Option<Arc<FieldLabels>>,
}

impl ReadMask {
    pub(super) fn opened(self, path: PathBuf, reloaded: bool) -> Event {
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
pub(super) fn read_mask(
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
pub(super) fn open_store(w: &Worker, path: PathBuf, reloaded: bool) -> Result<(), String> {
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
pub(super) fn read_store(w: &Worker, path: &Path) -> Result<(ReadMask, Prepared), String> {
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

pub(super) fn prepare_fields(w: &Worker, mask: &Mask, kind: FieldKind) -> Result<(), String> {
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
pub(super) fn prepare_selection(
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
pub(super) fn prepare_styled(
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
pub(super) fn styled(
    w: &Worker,
    selected: &Selected,
    kind: FieldKind,
    last: bool,
) -> Result<Event, String> {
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

pub(super) fn prepare(w: &Worker, mask: &Mask, kind: FieldKind) -> Result<Prepared, String> {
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

pub(super) struct Worker {
    pub(super) generation: u64,
    pub(super) current: Arc<AtomicU64>,
    pub(super) sender: Sender<(u64, Event)>,
    pub(super) status: Arc<Mutex<Status>>,
    pub(super) layer_cache: Arc<Mutex<LayerCache>>,
}

impl Worker {
    pub(super) fn stale(&self) -> bool {
        self.current.load(Ordering::SeqCst) != self.generation
    }

    pub(super) fn check(&self) -> Result<(), String> {
        if self.stale() {
            Err("superseded".into())
        } else {
            Ok(())
        }
    }

    pub(super) fn send(&self, e: Event) {
        // The viewer may have closed: nothing to do then.
        let _ = self.sender.send((self.generation, e));
    }

    pub(super) fn set_stage(&self, stage: Option<String>, total: u64) {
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
