//! What several commands share: finding and loading the input, parsing vectors and sizes.

use anyhow::{bail, Result};
use glam::DVec3;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tricast::cpu::composite::Translucency;
use tricast::field::label_layers::{check_layers, label_layers};
use tricast::field::{
    memory, store, Field, FieldKind, FieldLabels, DEFAULT_H_OFFSET, DEFAULT_H_WEIGHT,
};
use tricast::scene::{LabelOpacity, Selected, Selection, Translucent};
use tricast::volume::{self, format_runs, ColourTable, LabelSet, Mask, MaskRule};

/// The bundled default volume (the Stanford bunny, see assets/CREDITS.md).
pub const DEFAULT_ASSET: &str = "assets/bunny_256.nii.gz";

/// The input file, or the bundled default: looked up in the working directory, then in the
/// source tree the binary was built from.
pub fn input_path(file: Option<&Path>) -> Result<PathBuf> {
    if let Some(f) = file {
        return Ok(f.to_path_buf());
    }
    let here = PathBuf::from(DEFAULT_ASSET);
    if here.exists() {
        return Ok(here);
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_ASSET);
    if built.exists() {
        return Ok(built);
    }
    bail!("no input file given and the bundled default {DEFAULT_ASSET} was not found")
}

/// `--opacity`: per-label opacity of a label map.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct OpacityArgs {
    /// Opacity of labels (with --labels): `3=0.3` (repeatable, or `3=0.3,17=0.5`), `0.5` for
    /// every label not listed; 0 hides a label. A translucent label gets a field of its own
    /// and lets the labels behind and inside it show through; the CPU composites them over
    /// either backend's frame of the opaque labels.
    #[arg(long, value_name = "[L=]A")]
    pub opacity: Vec<String>,
}

impl OpacityArgs {
    /// The `--opacity` arguments; `None` when there are none.
    pub fn parse(&self) -> Result<Option<LabelOpacity>> {
        if self.opacity.is_empty() {
            return Ok(None);
        }
        let mut o = LabelOpacity::default();
        for text in &self.opacity {
            o.add(text).map_err(anyhow::Error::msg)?;
        }
        Ok(Some(o))
    }

    /// The parsed opacity, refused where it cannot apply: without `--labels` (it is per
    /// label) and for a store (it needs the label map of a volume file).
    pub fn for_input(&self, path: &Path, mask: &MaskArgs) -> Result<Option<LabelOpacity>> {
        let Some(o) = self.parse()? else {
            return Ok(None);
        };
        if tricast::field::store::is_store(path) {
            bail!(
                "{} is a tricast store: --opacity needs the label map of a volume file",
                path.display()
            );
        }
        if mask.label_set().is_none() {
            bail!("--opacity needs --labels (or --label): it is per label");
        }
        Ok(Some(o))
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct MaskArgs {
    /// Use one label of a label map: inside is `value == N` (the same as `--labels N`).
    #[arg(long, value_name = "N", conflicts_with_all = ["threshold", "labels"])]
    pub label: Option<i64>,
    /// Label map: the surface of the union of these labels (`all`, or e.g. `3,17`), each hit
    /// coloured by its label.
    #[arg(long, value_name = "all|L1,L2,...", conflicts_with = "threshold")]
    pub labels: Option<LabelSet>,
    /// Label colours from a FreeSurfer / Slicer LUT or an ITK-SNAP label file (labels it lacks
    /// get the default palette).
    #[arg(long, value_name = "FILE")]
    pub colors: Option<PathBuf>,
    /// Gray data: inside is `value > T`.
    #[arg(long, value_name = "T")]
    pub threshold: Option<f64>,
    /// The resolution level of a multiscale OME-Zarr image (default 0, the finest; `tricast
    /// info` lists them).
    #[arg(long, value_name = "N")]
    pub level: Option<usize>,
}

impl MaskArgs {
    pub fn read_options(&self) -> volume::ReadOptions {
        volume::ReadOptions { level: self.level }
    }

    pub fn rule(&self) -> MaskRule {
        match (self.label, self.threshold) {
            (Some(l), _) => MaskRule::Label(l),
            (None, Some(t)) => MaskRule::Threshold(t),
            _ => MaskRule::NonZero,
        }
    }

    /// The labels that colour the surface, when a label map is asked for.
    pub fn label_set(&self) -> Option<LabelSet> {
        match (&self.labels, self.label) {
            (Some(set), _) => Some(set.clone()),
            (None, Some(l)) => Some(LabelSet::List(vec![l])),
            _ => None,
        }
    }
}

/// What a command renders: the mask, and the labels colouring its surface when asked for.
pub struct Input {
    /// The opaque labels' voxels (all of the selection without `--opacity`).
    pub mask: Mask,
    pub labels: Option<FieldLabels>,
    /// The labels `--opacity` makes translucent.
    pub translucent: Option<Translucent>,
}

/// Load a file and make its mask (or its label map, with `--labels`/`--label`), timing each
/// step on stderr. A colour table is read first, so a broken one fails fast.
///
/// The memory the preprocessing into `kind` will need is checked as soon as the header gives
/// the size (before the voxel data is allocated), and again with the surface size for the
/// smooth field; see `field::memory`.
pub fn load_input(path: &Path, args: &MaskArgs, kind: FieldKind, verbose: bool) -> Result<Input> {
    load_input_with_opacity(path, args, &LabelOpacity::default(), kind, verbose)
}

/// The labels' colour table: `--colors`, else a Slicer segmentation's own segment colours,
/// else none (the default palette); with where it came from.
pub fn colour_table(path: &Path, args: &MaskArgs) -> Result<(Option<ColourTable>, String)> {
    let is_nrrd = {
        let name = path.to_string_lossy().to_ascii_lowercase();
        name.ends_with(".nrrd") || name.ends_with(".nhdr")
    };
    Ok(match &args.colors {
        Some(c) => (Some(volume::read_colour_table(c)?), c.display().to_string()),
        None if args.label_set().is_some() && is_nrrd => match volume::segment_colours(path)? {
            Some(t) => (Some(t), "the segment colours of the file".to_string()),
            None => (None, String::new()),
        },
        None => (None, String::new()),
    })
}

/// [`load_input`] with an opacity per label: the translucent labels come apart from the mask.
pub fn load_input_with_opacity(
    path: &Path,
    args: &MaskArgs,
    opacity: &LabelOpacity,
    kind: FieldKind,
    verbose: bool,
) -> Result<Input> {
    let set = args.label_set();
    if set.is_none() && args.colors.is_some() {
        bail!("--colors needs --labels (or --label)");
    }
    let (table, colour_source) = colour_table(path, args)?;
    let t = Instant::now();
    let labelled = set.is_some();
    let item = std::rc::Rc::new(std::cell::Cell::new(1usize));
    let item_seen = item.clone();
    let reading = super::progress::Bars::stderr();
    let vol = volume::load_options_with(
        path,
        &args.read_options(),
        move |dims, bytes| {
            item_seen.set(bytes);
            memory::check_preprocessing(dims, bytes, kind, labelled, None)
        },
        &reading,
    )?;
    drop(reading);
    let check_surface = |mask: &Mask| -> Result<()> {
        let surface = memory::surface_voxels(mask);
        memory::check_preprocessing(mask.dims, item.get(), kind, labelled, Some(surface))
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    };
    let selection = Selection {
        rule: args.rule(),
        labels: set,
        colours: table,
        opacity: opacity.clone(),
    };
    let Selected {
        mask,
        labels,
        translucent,
    } = selection.apply(&vol)?;
    drop(vol);
    check_surface(&mask)?;
    if verbose {
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let [nx, ny, nz] = mask.dims;
        match &labels {
            None => eprintln!(
                "loaded {} ({nx}×{ny}×{nz}, {} inside) in {ms:.0} ms",
                path.display(),
                mask.count_inside(),
            ),
            Some(labels) => {
                let map = &labels.map;
                let selected = &map.values[1..];
                let from_table = selection.colours.as_ref().map_or(0, |t| {
                    selected
                        .iter()
                        .filter(|v| t.entries.contains_key(v))
                        .count()
                });
                eprintln!(
                    "loaded {} ({nx}×{ny}×{nz}), {} label{} ({}), {} voxels inside, in {ms:.0} ms; colours: {}",
                    path.display(),
                    selected.len(),
                    if selected.len() == 1 { "" } else { "s" },
                    format_runs(selected, 6),
                    mask.dims.iter().product::<usize>() - map.counts[0],
                    if selection.colours.is_some() {
                        format!(
                            "{colour_source} ({from_table} of {} labels; the rest from the default palette)",
                            selected.len()
                        )
                    } else {
                        "default palette".into()
                    }
                );
                if let Some(t) = &translucent {
                    let values: Vec<i64> = t.labels.iter().map(|l| l.value).collect();
                    eprintln!(
                        "translucent: {} label{} ({}), a field each",
                        values.len(),
                        if values.len() == 1 { "" } else { "s" },
                        format_runs(&values, 6)
                    );
                }
            }
        }
    }
    Ok(Input {
        mask,
        labels,
        translucent,
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FieldChoice {
    /// Distance g combined with the neighbour count h (the paper's gray field).
    Gray,
    /// The raw mask as ±1/2.
    Binary,
    /// The sign-constrained smooth field (minimal curvature subject to the mask's signs).
    Smooth,
}

#[derive(Debug, Clone, clap::Args)]
pub struct FieldArgs {
    /// Which field the surface is the zero set of [default: smooth, or a store's own]: the
    /// smooth one takes seconds for a mask of 256³; the gray one is the paper's, ready in a
    /// fraction of that.
    #[arg(long, value_enum)]
    pub field: Option<FieldChoice>,
    /// Weight of the neighbour-count term of the gray field (0 = pure distance).
    #[arg(long, default_value_t = DEFAULT_H_WEIGHT)]
    pub h_weight: f64,
    /// Neighbour share (h/26) where the h term is zero.
    #[arg(long, default_value_t = DEFAULT_H_OFFSET)]
    pub h_offset: f64,
}

impl FieldArgs {
    /// Was a field named (rather than the default, or a store's own, taken)?
    pub fn explicit(&self) -> bool {
        self.field.is_some()
    }

    pub fn kind(&self) -> Result<FieldKind> {
        if !self.h_weight.is_finite() || !self.h_offset.is_finite() {
            bail!("--h-weight and --h-offset must be finite numbers");
        }
        Ok(match self.field.unwrap_or(FieldChoice::Smooth) {
            FieldChoice::Gray => FieldKind::Gray {
                h_weight: self.h_weight,
                h_offset: self.h_offset,
            },
            FieldChoice::Binary => FieldKind::Binary,
            FieldChoice::Smooth => FieldKind::Smooth {
                margin: tricast::field::smooth::DEFAULT_MARGIN,
            },
        })
    }
}

/// What a command draws: the field, the labels colouring it, and the mask it was made from.
pub struct Drawn {
    pub field: Field,
    pub labels: Option<FieldLabels>,
    /// Only when asked for ([`load_field`]'s `with_mask`).
    pub mask: Option<Mask>,
}

/// [`Drawn`] with the translucent labels of `--opacity`, each in a field of its own.
pub struct TranslucentDrawn {
    pub drawn: Drawn,
    pub translucency: Option<Translucency>,
    /// Time the translucent labels' fields took, milliseconds.
    pub layers_ms: f64,
}

/// [`load_field`] with an opacity per label, for the commands that draw the opaque labels on
/// several backends (`what`: the command, for the error when no label is opaque).
pub fn load_translucent(
    path: &Path,
    args: &MaskArgs,
    opacity: &LabelOpacity,
    kind: FieldKind,
    with_mask: bool,
    what: &str,
) -> Result<TranslucentDrawn> {
    let input = load_input_with_opacity(path, args, opacity, kind, true)?;
    if !input.mask.inside.iter().any(|&v| v) {
        bail!(
            "{what} --opacity needs at least one opaque label: it frames and draws the opaque labels' field on each backend, with the translucent ones over it (`tricast render` draws translucent labels alone)"
        );
    }
    let t0 = Instant::now();
    let translucency = match input.translucent {
        None => None,
        Some(t) => {
            check_layers(&t.map, &t.labels, kind)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            let bars = super::progress::Bars::stderr();
            Some(Translucency::new(label_layers(
                t.map, t.affine, &t.labels, kind, &bars,
            )?))
        }
    };
    let layers_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mask = with_mask.then(|| input.mask.clone());
    let field = make_field(input.mask, kind, path, true)?;
    Ok(TranslucentDrawn {
        layers_ms,
        drawn: Drawn {
            field,
            labels: input.labels,
            mask,
        },
        translucency,
    })
}

/// What [`load_field_with_opacity`] makes: as [`load_field`]'s arguments (`verbose`: the
/// translucent path always reports), and the command, for its errors.
pub struct FieldRequest<'a> {
    pub kind: FieldKind,
    pub explicit: bool,
    pub with_mask: bool,
    pub verbose: bool,
    pub what: &'a str,
}

/// [`load_field`], or [`load_translucent`] when `opacity` gives translucent labels; the layers
/// come with the time they took (ms).
pub fn load_field_with_opacity(
    path: &Path,
    args: &MaskArgs,
    opacity: &OpacityArgs,
    r: FieldRequest,
) -> Result<(Drawn, Option<(Translucency, f64)>)> {
    let FieldRequest {
        kind,
        explicit,
        with_mask,
        verbose,
        what,
    } = r;
    Ok(match opacity.for_input(path, args)? {
        Some(o) => {
            let t = load_translucent(path, args, &o, kind, with_mask, what)?;
            (t.drawn, t.translucency.map(|l| (l, t.layers_ms)))
        }
        None => (
            load_field(path, args, kind, explicit, with_mask, verbose)?,
            None,
        ),
    })
}

/// The field `path` gives: a store's own (`tricast preprocess`), or its mask preprocessed
/// again when `explicit` asks for another kind; else the volume file loaded, masked and
/// preprocessed into `kind`. The mask options belong to volume files: a store holds its
/// selection.
pub fn load_field(
    path: &Path,
    args: &MaskArgs,
    kind: FieldKind,
    explicit: bool,
    with_mask: bool,
    verbose: bool,
) -> Result<Drawn> {
    if !store::is_store(path) {
        let input = load_input(path, args, kind, verbose)?;
        let mask = with_mask.then(|| input.mask.clone());
        let field = make_field(input.mask, kind, path, verbose)?;
        return Ok(Drawn {
            field,
            labels: input.labels,
            mask,
        });
    }
    refuse_mask_options(path, args)?;
    let t = Instant::now();
    let stored_kind = store::info(path).map_err(anyhow::Error::msg)?.kind;
    let bars = super::progress::Bars::stderr();
    if !explicit || stored_kind == kind {
        let stored = store::open(path, with_mask, &bars).map_err(anyhow::Error::msg)?;
        drop(bars);
        if verbose {
            eprintln!(
                "opened the store {} ({} field of {}, {} stored blocks) in {:.0} ms",
                path.display(),
                stored_kind.name(),
                stored.source,
                stored.field.values.stored_blocks(),
                t.elapsed().as_secs_f64() * 1e3
            );
        }
        return Ok(Drawn {
            field: stored.field,
            labels: stored.labels,
            mask: stored.mask,
        });
    }
    // Another kind: the mask made into it again; the stored field is not read.
    let stored = store::open_mask(path, &bars).map_err(anyhow::Error::msg)?;
    drop(bars);
    if verbose {
        eprintln!(
            "the store {} holds the {} field of {}: preprocessing its mask (read in {:.0} ms) into the {} field",
            path.display(),
            stored_kind.name(),
            stored.source,
            t.elapsed().as_secs_f64() * 1e3,
            kind.name()
        );
    }
    let mask = stored.mask;
    // As for a file: the preprocessing's memory, checked before it starts.
    let surface = memory::surface_voxels(&mask);
    memory::check_preprocessing(mask.dims, 1, kind, stored.labels.is_some(), Some(surface))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let kept = with_mask.then(|| mask.clone());
    let field = make_field(mask, kind, path, verbose)?;
    Ok(Drawn {
        field,
        labels: stored.labels,
        mask: kept,
    })
}

/// A store holds its selection: the mask options are for volume files.
pub fn refuse_mask_options(path: &Path, args: &MaskArgs) -> Result<()> {
    if args.label.is_some()
        || args.labels.is_some()
        || args.threshold.is_some()
        || args.level.is_some()
        || args.colors.is_some()
    {
        bail!(
            "{} is a tricast store: its mask and labels were chosen when it was written (tricast preprocess); --label, --labels, --threshold, --level and --colors apply to volume files",
            path.display()
        );
    }
    Ok(())
}

/// Preprocess a mask into a field (the mask is dropped once padded); errors when no surface
/// remains.
pub fn make_field(mask: Mask, kind: FieldKind, path: &Path, verbose: bool) -> Result<Field> {
    let t = Instant::now();
    let bars = super::progress::Bars::stderr();
    let field = Field::from_owned_mask_with(mask, kind, &bars)?;
    drop(bars);
    if field.inside_bounds_world().is_none() {
        bail!(
            "{}: the mask has no surface left after preprocessing (only isolated voxels, which the gray field removes; try --field binary or --h-weight 0)",
            path.display()
        );
    }
    if verbose {
        eprintln!(
            "field ({}) in {:.0} ms",
            kind.name(),
            t.elapsed().as_secs_f64() * 1e3
        );
    }
    Ok(field)
}

/// Parse `X,Y,Z`.
pub fn parse_vec3(s: &str) -> Result<DVec3, String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("expected X,Y,Z, got {s:?}"));
    }
    let mut v = [0.0; 3];
    for (i, p) in parts.iter().enumerate() {
        v[i] = p
            .trim()
            .parse::<f64>()
            .map_err(|_| format!("not a number: {p:?}"))?;
        if !v[i].is_finite() {
            return Err(format!("not a finite number: {p:?}"));
        }
    }
    Ok(DVec3::from_array(v))
}

/// Parse `WxH`.
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WxH, got {s:?}"))?;
    let w: usize = w
        .trim()
        .parse()
        .map_err(|_| format!("bad width in {s:?}"))?;
    let h: usize = h
        .trim()
        .parse()
        .map_err(|_| format!("bad height in {s:?}"))?;
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(format!(
            "image size {w}x{h} must be between 1x1 and 16384x16384"
        ));
    }
    Ok((w, h))
}
