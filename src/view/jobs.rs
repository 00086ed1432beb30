//! Loading and preprocessing off the event loop: each request runs on its own thread and
//! reports back through a channel; a newer request makes older ones stale (their results are
//! dropped, and the library's long loops stop through [`Progress::cancelled`]).

use crate::field::edit::VoxelBox;
use crate::field::gpu_layout::BrickLayout;
use crate::field::store;
use crate::field::{memory, pad_mask, Field, FieldKind, FieldLabels, PAD};
use crate::progress::Progress;
use crate::render::Shading;
use crate::volume::{self, LabelSet, Mask, MaskRule, Volume, VolumeInfo, Voxels};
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
}

impl Default for Jobs {
    fn default() -> Self {
        Self::new()
    }
}

/// Longest wait (seconds) for the smooth field before something is shown: beyond it the gray
/// field (a second or less) is shown first.
const PREVIEW_AFTER_SECONDS: f64 = 2.0;

/// The cheap field shown first when `kind` would take long to compute for `mask`.
fn preview_kind(kind: FieldKind, mask: &Mask) -> Option<FieldKind> {
    match kind {
        FieldKind::Smooth { .. } => {
            let surface = crate::field::memory::surface_voxels(mask);
            let threads = rayon::current_num_threads();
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
        self.spawn(move |w| {
            if store::is_store(&path) {
                return open_store(w, path, false);
            }
            let read = read_mask(w, &path, rule, labels.as_ref(), kind)?;
            let mask = read.mask.clone();
            w.send(read.opened(path, false));
            w.check()?;
            prepare_fields(w, &mask, kind)
        });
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
        self.spawn(move |w| {
            if store::is_store(&path) {
                // A store rewritten is opened again whole: its field is ready.
                return open_store(w, path, true);
            }
            let read = read_mask(w, &path, rule, labels.as_ref(), kind)?;
            let local = shown.filter(|s| {
                s.labels.is_some() == read.labels.is_some()
                    && s.mask.dims == read.mask.dims
                    && s.mask.affine == read.mask.affine
                    && s.field.kind == kind
            });
            let Some(shown) = local else {
                let mask = read.mask.clone();
                w.send(read.opened(path, true));
                w.check()?;
                return prepare_fields(w, &mask, kind);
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
    rule: MaskRule,
    labels: Option<&LabelSet>,
    kind: FieldKind,
) -> Result<ReadMask, String> {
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
            let colours = volume::palette_for(&map, None, Shading::default().colour);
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
    if let Some(preview) = preview_kind(kind, mask) {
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
mod tests {
    use super::*;
    use std::time::Duration;

    fn wait_for(jobs: &Jobs, n: usize, seconds: u64) -> Vec<Event> {
        let mut out = Vec::new();
        let t = Instant::now();
        while out.len() < n && t.elapsed() < Duration::from_secs(seconds) {
            out.extend(jobs.poll());
            std::thread::sleep(Duration::from_millis(5));
        }
        out
    }

    /// The shared sphere as raw data with its sidecar in a fresh folder, `edit` applied to its
    /// bytes (x fastest).
    fn write_sphere(dir: &Path, edit: impl Fn(usize, usize, usize) -> Option<u8>) -> PathBuf {
        let mut bytes = std::fs::read("tests/data/analytic_sphere_64.raw").expect("raw");
        for k in 0..64 {
            for j in 0..64 {
                for i in 0..64 {
                    if let Some(v) = edit(i, j, k) {
                        bytes[i + 64 * (j + 64 * k)] = v;
                    }
                }
            }
        }
        std::fs::create_dir_all(dir).expect("dir");
        std::fs::copy(
            "tests/data/analytic_sphere_64.json",
            dir.join("analytic_sphere_64.json"),
        )
        .expect("sidecar");
        std::fs::write(dir.join("analytic_sphere_64.raw"), bytes).expect("raw");
        dir.join("analytic_sphere_64.json")
    }

    #[test]
    fn a_reload_brings_the_field_up_to_date() {
        let dir = std::env::temp_dir().join(format!("tricast-reload-{}", std::process::id()));
        let path = write_sphere(&dir, |_, _, _| None);
        let jobs = Jobs::new();
        let kind = FieldKind::default();
        jobs.open(path.clone(), MaskRule::NonZero, None, kind);
        let events = wait_for(&jobs, 2, 60);
        let (Event::Opened { mask, .. }, Event::Field { prepared, .. }) = (&events[0], &events[1])
        else {
            panic!("expected the mask and the field");
        };
        let shown = Some(Shown {
            mask: mask.clone(),
            field: prepared.field.clone(),
            labels: None,
        });
        let before = prepared.field.values.to_dense();
        // Unchanged on disk: nothing to show.
        let again = shown.as_ref().map(|s| Shown {
            mask: s.mask.clone(),
            field: s.field.clone(),
            labels: None,
        });
        jobs.reload(path.clone(), MaskRule::NonZero, None, kind, again);
        assert!(wait_for(&jobs, 1, 2).is_empty());
        // A bump on the sphere's +x side.
        write_sphere(&dir, |i, j, k| {
            ((50..56).contains(&i) && (28..36).contains(&j) && (28..36).contains(&k)).then_some(1)
        });
        jobs.reload(path.clone(), MaskRule::NonZero, None, kind, shown);
        let events = wait_for(&jobs, 2, 60);
        let (Event::Opened { mask, reloaded, .. }, Event::Field { prepared, last, .. }) =
            (&events[0], &events[1])
        else {
            panic!("expected the new mask and its field");
        };
        assert!(*reloaded && *last);
        // The gray field's update is exact (`field::edit`).
        let fresh = Field::from_mask(mask, kind);
        assert_eq!(prepared.field.values.to_dense(), fresh.values.to_dense());
        assert_ne!(fresh.values.to_dense(), before, "the change shows");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_reload_of_new_labels_brings_them_with_the_field() {
        let dir = std::env::temp_dir().join(format!("tricast-relabel-{}", std::process::id()));
        let path = write_sphere(&dir, |_, _, _| None);
        let jobs = Jobs::new();
        let kind = FieldKind::default();
        jobs.open(path.clone(), MaskRule::NonZero, Some(LabelSet::All), kind);
        let events = wait_for(&jobs, 2, 60);
        let (
            Event::Opened {
                mask,
                labels: Some(labels),
                ..
            },
            Event::Field { prepared, .. },
        ) = (&events[0], &events[1])
        else {
            panic!("expected the labelled mask and the field");
        };
        assert_eq!(labels.map.values, vec![0, 1]);
        let shown = Shown {
            mask: mask.clone(),
            field: prepared.field.clone(),
            labels: Some(labels.clone()),
        };
        let field_before = prepared.field.clone();
        // The sphere's +x half relabelled 2: the same mask, new labels.
        let raw = std::fs::read("tests/data/analytic_sphere_64.raw").expect("raw");
        write_sphere(&dir, |i, j, k| {
            (i >= 32 && raw[i + 64 * (j + 64 * k)] != 0).then_some(2)
        });
        jobs.reload(
            path.clone(),
            MaskRule::NonZero,
            Some(LabelSet::All),
            kind,
            Some(shown),
        );
        let events = wait_for(&jobs, 2, 60);
        let (
            Event::Opened {
                labels: Some(labels),
                reloaded,
                ..
            },
            Event::Field { prepared, .. },
        ) = (&events[0], &events[1])
        else {
            panic!("expected the new labels and the field");
        };
        assert!(*reloaded);
        assert_eq!(labels.map.values, vec![0, 1, 2]);
        // The mask did not change: the same field.
        assert!(Arc::ptr_eq(&prepared.field, &field_before));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn open_reports_the_mask_then_the_fields() {
        let jobs = Jobs::new();
        jobs.open(
            "tests/data/analytic_sphere_64.nii.gz".into(),
            MaskRule::NonZero,
            None,
            FieldKind::default(),
        );
        let events = wait_for(&jobs, 2, 60);
        assert!(matches!(events[0], Event::Opened { .. }));
        match &events[1] {
            Event::Field { kind, last, .. } => {
                assert_eq!(*kind, FieldKind::default());
                assert!(*last);
            }
            _ => panic!("expected a field"),
        }
        let t = Instant::now();
        while jobs.busy() && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(!jobs.busy());
        assert!(jobs.status().stage.is_none());
    }

    #[test]
    fn a_small_mask_gets_its_smooth_field_without_a_gray_preview() {
        // The shared sphere's smooth field takes a fraction of a second: no preview first.
        let jobs = Jobs::new();
        let smooth = FieldKind::Smooth {
            margin: crate::field::smooth::DEFAULT_MARGIN,
        };
        jobs.open(
            "tests/data/analytic_sphere_64.nii.gz".into(),
            MaskRule::NonZero,
            None,
            smooth,
        );
        let events = wait_for(&jobs, 2, 60);
        match &events[1] {
            Event::Field { kind, last, .. } => assert!(*kind == smooth && *last),
            _ => panic!("expected the smooth field"),
        }
    }

    #[test]
    fn labels_come_with_their_colours() {
        let jobs = Jobs::new();
        jobs.open(
            "tests/data/dk_atlas_labels_1mm.nii.gz".into(),
            MaskRule::NonZero,
            Some(LabelSet::List(vec![3, 17])),
            FieldKind::default(),
        );
        let events = wait_for(&jobs, 1, 60);
        match &events[0] {
            Event::Opened { labels, .. } => {
                let l = labels.as_ref().expect("labels");
                assert_eq!(l.map.values, vec![0, 3, 17]);
                assert_eq!(l.colours.len(), 3);
                assert_ne!(l.colours[1], l.colours[2]);
            }
            _ => panic!("expected the opened volume"),
        }
        jobs.cancel();
    }

    #[test]
    fn a_store_opens_with_its_own_field_and_labels() {
        let dir = std::env::temp_dir().join(format!("tricast-view-store-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let vol = volume::load(Path::new("tests/data/dk_atlas_labels_1mm.nii.gz")).unwrap();
        let map = vol.label_map(&LabelSet::List(vec![3, 17])).unwrap();
        let mask = map.mask(vol.affine);
        let colours = volume::palette_for(&map, None, Shading::default().colour);
        let labels = FieldLabels::new(map, colours).unwrap();
        let field = Field::from_mask(&mask, FieldKind::Binary);
        let path = dir.join("atlas.tricast");
        let progress = crate::progress::NoProgress;
        store::write(
            &path,
            &field,
            &mask,
            Some(&labels),
            "atlas",
            store::Overwrite::Never,
            &progress,
        )
        .unwrap();
        // The smooth field is asked for; the store's binary field is what comes, at once.
        let jobs = Jobs::new();
        let smooth = FieldKind::Smooth {
            margin: crate::field::smooth::DEFAULT_MARGIN,
        };
        jobs.open(path.clone(), MaskRule::NonZero, None, smooth);
        let events = wait_for(&jobs, 2, 60);
        match &events[0] {
            Event::Opened {
                mask: m,
                labels: l,
                info,
                ..
            } => {
                assert_eq!(m.inside, mask.inside);
                assert_eq!(l.as_ref().expect("labels").map.values, vec![0, 3, 17]);
                assert_eq!(info.inside, mask.count_inside());
            }
            _ => panic!("expected the opened store"),
        }
        match &events[1] {
            Event::Field {
                kind,
                last,
                prepared,
            } => {
                assert!(*kind == FieldKind::Binary && *last);
                assert_eq!(prepared.field.values, field.values);
            }
            _ => panic!("expected the stored field"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn cancelling_stops_the_smooth_field_inside_its_solver() {
        // bunny_256's smooth field takes 16 s or more here; after the gray preview arrives, a
        // cancel must end the request within a few seconds, and report a stage on the way.
        let jobs = Jobs::new();
        jobs.open(
            "assets/bunny_256.nii.gz".into(),
            MaskRule::NonZero,
            None,
            FieldKind::Smooth {
                margin: crate::field::smooth::DEFAULT_MARGIN,
            },
        );
        let events = wait_for(&jobs, 2, 120);
        assert!(
            matches!(events.get(1), Some(Event::Field { last: false, .. })),
            "expected the gray preview first"
        );
        std::thread::sleep(Duration::from_millis(300));
        let status = jobs.status();
        assert!(
            status.stage.is_some(),
            "no stage reported during the smooth field"
        );
        let t = Instant::now();
        jobs.cancel();
        while jobs.busy() && t.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(!jobs.busy());
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "cancel took {:?}",
            t.elapsed()
        );
    }

    #[test]
    fn a_bad_file_is_reported_and_a_newer_request_wins() {
        let jobs = Jobs::new();
        jobs.open(
            "tests/data/no_such_file.nii".into(),
            MaskRule::NonZero,
            None,
            FieldKind::default(),
        );
        let events = wait_for(&jobs, 1, 60);
        match &events[0] {
            Event::Failed(msg) => assert!(msg.contains("no_such_file"), "{msg}"),
            _ => panic!("expected a failure"),
        }
        // A stale request's results never arrive.
        jobs.open(
            "tests/data/analytic_sphere_64.nii.gz".into(),
            MaskRule::NonZero,
            None,
            FieldKind::default(),
        );
        jobs.cancel();
        std::thread::sleep(Duration::from_millis(300));
        assert!(wait_for(&jobs, 1, 2).is_empty());
    }
}
