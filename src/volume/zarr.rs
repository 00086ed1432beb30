//! Zarr arrays (v2 and v3) and OME-Zarr multiscale images, read with the `zarrs` crate
//! (sharding, gzip, blosc, zstd, …), chunk by chunk straight into the volume's values: no
//! second copy of the array is held.
//!
//! # What a path may be
//! A directory holding an array (`zarr.json` with `"node_type": "array"`, or `.zarray`), or a
//! group (`zarr.json` group, or `.zgroup`) whose attributes carry OME-NGFF `multiscales`
//! (0.4: `attributes.multiscales`; 0.5: `attributes.ome.multiscales`): its level 0, or the level
//! [`ReadOptions::level`] asks for (`--level N`). [`levels`] lists them (`tricast info`).
//!
//! # Axes and types
//! The array's last three axes are z, y, x (C order, as OME-Zarr stores images): they become
//! the grid's `[x, y, z]` without reordering. Leading axes (time, channel) must have size 1.
//! Types: bool and uint8 (as uint8), int8 (→ int16), int16, uint16, int32, uint32 / int64 /
//! uint64 (→ int32 when every value fits), float32, float64 (→ float32). A missing chunk reads
//! as the array's fill value (Zarr's rule; writers leave out the chunks that hold only the fill
//! value), and the reader says so once, with how many ([`Progress::warn`]): a store copied in
//! part would otherwise look like a mask with holes.
//!
//! # Geometry
//! World = the level's `coordinateTransformations` (scale, then translation) followed by the
//! multiscale's own, on the z, y, x axes; units are taken as they are. A plain array has spacing
//! 1 and the identity affine.

use super::{MaskRule, ReadOptions, Volume, VolumeError, Voxels};
use crate::progress::Progress;
use glam::{DMat4, DVec4};
use rayon::prelude::*;
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;
use zarrs::array::{data_type, Array, ArraySubset};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::Group;

/// Is `path` a Zarr node (array or group) directory?
pub fn is_zarr(path: &Path) -> bool {
    path.is_dir()
        && ["zarr.json", ".zarray", ".zgroup"]
            .iter()
            .any(|f| path.join(f).is_file())
}

/// One resolution level of an OME-Zarr image.
#[derive(Debug, Clone, PartialEq)]
pub struct Level {
    /// The array's path inside the group.
    pub path: String,
    /// `[x, y, z]`.
    pub dims: [usize; 3],
    /// Voxel index → world.
    pub affine: DMat4,
}

type Store = Arc<FilesystemStore>;

/// Largest decoded chunk (or shard) accepted: each is decoded whole.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

fn store(path: &Path) -> Result<Store, String> {
    FilesystemStore::new(path)
        .map(Arc::new)
        .map_err(|e| format!("cannot open the Zarr store: {e}"))
}

/// The multiscales entry of a group's attributes (OME-NGFF 0.4 or 0.5), if any.
fn multiscales(attrs: &serde_json::Map<String, Value>) -> Option<&Value> {
    attrs
        .get("ome")
        .and_then(|o| o.get("multiscales"))
        .or_else(|| attrs.get("multiscales"))
        .and_then(|m| m.get(0))
}

/// Scale and translation (z, y, x) of a list of OME coordinate transformations, composed in
/// order onto `(scale, translation)`.
fn compose(
    transforms: Option<&Value>,
    ndim: usize,
    (mut scale, mut shift): ([f64; 3], [f64; 3]),
) -> Result<([f64; 3], [f64; 3]), String> {
    let Some(list) = transforms else {
        return Ok((scale, shift));
    };
    let list = list
        .as_array()
        .ok_or("coordinateTransformations is not a list")?;
    for t in list {
        let kind = t.get("type").and_then(Value::as_str).unwrap_or("");
        let numbers = |key: &str| -> Result<[f64; 3], String> {
            let v: Vec<f64> = t
                .get(key)
                .and_then(Value::as_array)
                .ok_or_else(|| format!("a {kind} transformation without a {key} list"))?
                .iter()
                .map(|x| x.as_f64().ok_or(format!("{key} holds a non-number")))
                .collect::<Result<_, _>>()?;
            if v.len() != ndim {
                return Err(format!(
                    "{key} has {} entries for an array of {ndim} axes",
                    v.len()
                ));
            }
            let last = [v[ndim - 3], v[ndim - 2], v[ndim - 1]];
            if !last.iter().all(|x| x.is_finite()) {
                return Err(format!("{key} holds a non-finite number"));
            }
            Ok(last)
        };
        match kind {
            "scale" => {
                let s = numbers("scale")?;
                if s.iter().any(|&x| x <= 0.0) {
                    return Err(format!("scale {s:?} is not positive"));
                }
                for a in 0..3 {
                    scale[a] *= s[a];
                    shift[a] *= s[a];
                }
            }
            "translation" => {
                let t = numbers("translation")?;
                for a in 0..3 {
                    shift[a] += t[a];
                }
            }
            "identity" => {}
            other => return Err(format!("unsupported coordinate transformation {other:?}")),
        }
    }
    Ok((scale, shift))
}

/// Index `[x, y, z]` → world, from z, y, x scale and translation.
fn affine_of((scale, shift): ([f64; 3], [f64; 3])) -> DMat4 {
    DMat4::from_cols(
        DVec4::new(scale[2], 0.0, 0.0, 0.0),
        DVec4::new(0.0, scale[1], 0.0, 0.0),
        DVec4::new(0.0, 0.0, scale[0], 0.0),
        DVec4::new(shift[2], shift[1], shift[0], 1.0),
    )
}

/// Arrays of more chunks than this are not searched for missing ones (a `stat` per chunk; a
/// lying header could ask for billions).
const MAX_CHUNKS_COUNTED: u64 = 1 << 16;

/// How many of the array's chunks (shards, when sharded) have no stored object, as a note for
/// the user, or `None` when every chunk is there (or the array has more than
/// [`MAX_CHUNKS_COUNTED`] chunks). One `stat` per chunk, in parallel.
fn missing_chunks(store: &Store, array: &Array<FilesystemStore>, path: &Path) -> Option<String> {
    use zarrs::storage::ReadableStorageTraits;
    let grid = array.chunk_grid_shape().to_vec();
    let total = grid
        .iter()
        .try_fold(1u64, |a, &g| a.checked_mul(g))
        .filter(|&t| t <= MAX_CHUNKS_COUNTED)?;
    let missing: u64 = (0..total)
        .into_par_iter()
        .filter(|&c| {
            let mut rest = c;
            let mut idx = vec![0u64; grid.len()];
            for a in (0..grid.len()).rev() {
                idx[a] = rest % grid[a];
                rest /= grid[a];
            }
            // An unreadable chunk is not missing: reading it says what is wrong.
            matches!(store.size_key(&array.chunk_key(&idx)), Ok(None))
        })
        .count() as u64;
    (missing > 0).then(|| {
        format!(
            "{}: {missing} of {total} chunks are not stored; they read as the fill value",
            path.display()
        )
    })
}

fn open_array(store: &Store, node: &str) -> Result<Array<FilesystemStore>, String> {
    Array::open(store.clone(), node).map_err(|e| format!("cannot open the Zarr array {node}: {e}"))
}

/// `[x, y, z]` of an array whose leading axes have size 1.
fn grid_dims(shape: &[u64]) -> Result<[usize; 3], String> {
    let n = shape.len();
    if n < 3 {
        return Err(format!(
            "the array has {n} axes; a volume needs 3 (z, y, x)"
        ));
    }
    if let Some(a) = shape[..n - 3].iter().position(|&s| s != 1) {
        return Err(format!(
            "axis {a} has size {} (time or channel): only one 3D volume can be shown",
            shape[a]
        ));
    }
    let d = |v: u64| usize::try_from(v).map_err(|_| "the array is too large".to_string());
    Ok([d(shape[n - 1])?, d(shape[n - 2])?, d(shape[n - 3])?])
}

/// The levels of the OME-Zarr image at `path`; a plain array is one level with path "".
pub fn levels(path: &Path) -> Result<Vec<Level>, VolumeError> {
    levels_inner(path).map_err(|e| VolumeError::new(path, e))
}

fn levels_inner(path: &Path) -> Result<Vec<Level>, String> {
    let store = store(path)?;
    let is_array = path.join(".zarray").is_file()
        || std::fs::read_to_string(path.join("zarr.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
            .is_some_and(|m| m.get("node_type").and_then(Value::as_str) == Some("array"));
    if is_array {
        let array = open_array(&store, "/")?;
        return Ok(vec![Level {
            path: String::new(),
            dims: grid_dims(array.shape())?,
            affine: DMat4::IDENTITY,
        }]);
    }
    let group =
        Group::open(store.clone(), "/").map_err(|e| format!("not a Zarr array or group: {e}"))?;
    let ms = multiscales(group.attributes()).ok_or(
        "a Zarr group without OME multiscales metadata: give the path of an array inside it",
    )?;
    let datasets = ms
        .get("datasets")
        .and_then(Value::as_array)
        .filter(|d| !d.is_empty())
        .ok_or("the OME multiscales metadata lists no datasets")?;
    let mut out = Vec::with_capacity(datasets.len());
    for d in datasets {
        let rel = d
            .get("path")
            .and_then(Value::as_str)
            .ok_or("an OME dataset without a path")?;
        let node = format!("/{}", rel.trim_matches('/'));
        let array = open_array(&store, &node)?;
        let ndim = array.shape().len();
        let dims = grid_dims(array.shape())?;
        let own = compose(
            d.get("coordinateTransformations"),
            ndim,
            ([1.0; 3], [0.0; 3]),
        )
        .map_err(|e| format!("dataset {rel}: {e}"))?;
        let all = compose(ms.get("coordinateTransformations"), ndim, own)
            .map_err(|e| format!("multiscales: {e}"))?;
        out.push(Level {
            path: rel.to_string(),
            dims,
            affine: affine_of(all),
        });
    }
    Ok(out)
}

/// Read the whole level into values of type `T` (stored as `S`), one slab of chunks along z
/// at a time, slabs in parallel.
fn read_as<T, S>(
    array: &Array<FilesystemStore>,
    dims: [usize; 3],
    progress: &dyn Progress,
    convert: impl Fn(T) -> Option<S> + Sync,
) -> Result<Vec<S>, String>
where
    T: zarrs::array::ElementOwned + Copy + Send + Sync,
    S: Copy + Default + Send + Sync,
{
    let n = array.shape().len();
    let grid = array.chunk_grid_shape().to_vec();
    let [nx, ny, _] = dims;
    // The z range of each slab of chunks, and the matching pieces of the output.
    let mut out = vec![S::default(); dims[0] * dims[1] * dims[2]];
    let mut pieces = Vec::new();
    let mut rest: &mut [S] = &mut out;
    for slab in 0..grid[n - 3] {
        let mut idx = vec![0u64; n];
        idx[n - 3] = slab;
        let z = array
            .chunk_subset_bounded(&idx)
            .map_err(|e| format!("chunk {idx:?}: {e}"))?;
        let (piece, tail) = rest.split_at_mut(z.shape()[n - 3] as usize * nx * ny);
        pieces.push((slab, piece));
        rest = tail;
    }
    let bad = std::sync::atomic::AtomicBool::new(false);
    pieces
        .into_par_iter()
        .try_for_each(|(slab, dst)| -> Result<(), String> {
            if progress.cancelled() {
                return Err("cancelled".into());
            }
            for cy in 0..grid[n - 2] {
                for cx in 0..grid[n - 1] {
                    let mut idx = vec![0u64; n];
                    idx[n - 3] = slab;
                    idx[n - 2] = cy;
                    idx[n - 1] = cx;
                    let subset: ArraySubset = array
                        .chunk_subset_bounded(&idx)
                        .map_err(|e| format!("chunk {idx:?}: {e}"))?;
                    let values: Vec<T> = array
                        .retrieve_array_subset(&subset)
                        .map_err(|e| format!("chunk {idx:?}: {e}"))?;
                    let (start, size) = (subset.start(), subset.shape());
                    let [sz, sy, sx] = [size[n - 3], size[n - 2], size[n - 1]].map(|v| v as usize);
                    let [y0, x0] = [start[n - 2], start[n - 1]].map(|v| v as usize);
                    for z in 0..sz {
                        for y in 0..sy {
                            let row = &values[(z * sy + y) * sx..][..sx];
                            let at = (z * ny + y0 + y) * nx + x0;
                            for (d, &v) in dst[at..at + sx].iter_mut().zip(row) {
                                match convert(v) {
                                    Some(s) => *d = s,
                                    None => bad.store(true, std::sync::atomic::Ordering::Relaxed),
                                }
                            }
                        }
                    }
                }
            }
            progress.advance(1);
            Ok(())
        })?;
    if bad.into_inner() {
        return Err("values beyond the range tricast stores (int32, or float32)".into());
    }
    Ok(out)
}

/// Read a Zarr array or an OME-Zarr image's level (see the module doc).
pub fn read(
    path: &Path,
    opts: &ReadOptions,
    progress: &dyn Progress,
) -> Result<Volume, VolumeError> {
    read_inner(path, opts, progress).map_err(|e| VolumeError::new(path, e))
}

fn read_inner(path: &Path, opts: &ReadOptions, progress: &dyn Progress) -> Result<Volume, String> {
    let all = levels_inner(path)?;
    let index = opts.level.unwrap_or(0);
    let level = all.get(index).ok_or_else(|| {
        format!(
            "--level {index}: the image has {} level{} (0 to {})",
            all.len(),
            if all.len() == 1 { "" } else { "s" },
            all.len() - 1
        )
    })?;
    let store = store(path)?;
    let node = format!("/{}", level.path.trim_matches('/'));
    let array = open_array(&store, &node)?;
    let dims = level.dims;
    let dt = array.data_type().clone();
    let item = if dt == data_type::bool() || dt == data_type::uint8() {
        1
    } else if dt == data_type::int8() || dt == data_type::int16() || dt == data_type::uint16() {
        2
    } else {
        4
    };
    super::decode::checked_sizes(dims.map(|d| d as u64), item)?;
    // Every chunk is decoded whole before its part inside the array is kept.
    let n = array.shape().len();
    let chunk: Vec<u64> = array
        .chunk_shape(&vec![0; n])
        .map_err(|e| e.to_string())?
        .iter()
        .map(|c| c.get())
        .collect();
    let chunk_bytes = chunk
        .iter()
        .try_fold(item as u64, |a, &c| a.checked_mul(c))
        .filter(|&b| b <= MAX_CHUNK_BYTES);
    if chunk_bytes.is_none() {
        return Err(format!(
            "chunks of {chunk:?} values are too large (the limit is {} MiB per chunk)",
            MAX_CHUNK_BYTES >> 20
        ));
    }
    if let Some(note) = missing_chunks(&store, &array, path) {
        progress.warn(&note);
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let slabs = array.chunk_grid_shape()[array.shape().len() - 3];
    progress.stage(&format!("reading {name}"), slabs);
    let fits = |v: i64| i32::try_from(v).ok();
    let voxels = if dt == data_type::bool() {
        Voxels::U8(read_as(&array, dims, progress, |v: bool| {
            Some(u8::from(v))
        })?)
    } else if dt == data_type::uint8() {
        Voxels::U8(read_as(&array, dims, progress, |v: u8| Some(v))?)
    } else if dt == data_type::int8() {
        Voxels::I16(read_as(&array, dims, progress, |v: i8| Some(i16::from(v)))?)
    } else if dt == data_type::int16() {
        Voxels::I16(read_as(&array, dims, progress, |v: i16| Some(v))?)
    } else if dt == data_type::uint16() {
        Voxels::U16(read_as(&array, dims, progress, |v: u16| Some(v))?)
    } else if dt == data_type::int32() {
        Voxels::I32(read_as(&array, dims, progress, |v: i32| Some(v))?)
    } else if dt == data_type::uint32() {
        Voxels::I32(read_as(&array, dims, progress, |v: u32| {
            fits(i64::from(v))
        })?)
    } else if dt == data_type::int64() {
        Voxels::I32(read_as(&array, dims, progress, fits)?)
    } else if dt == data_type::uint64() {
        Voxels::I32(read_as(&array, dims, progress, |v: u64| {
            i64::try_from(v).ok().and_then(fits)
        })?)
    } else if dt == data_type::float32() {
        Voxels::F32(read_as(&array, dims, progress, |v: f32| Some(v))?)
    } else if dt == data_type::float64() {
        Voxels::F32(read_as(&array, dims, progress, |v: f64| {
            let f = v as f32;
            (f.is_finite() || !v.is_finite()).then_some(f)
        })?)
    } else {
        return Err(format!(
            "unsupported Zarr data type {} (expected bool, an integer type or float32/float64)",
            dt
        ));
    };
    super::decode::check_finite(&voxels)?;
    super::geometry::check_affine(&level.affine, "the OME coordinate transformations")?;
    Ok(Volume {
        dims,
        voxels,
        affine: level.affine,
        source: path.to_path_buf(),
    })
}

/// A Zarr array (or an OME-Zarr image's level) read as a mask one box at a time, each box
/// from the chunks it overlaps: chunked preprocessing never holds the whole array.
pub struct ZarrMask {
    array: Array<FilesystemStore>,
    dims: [usize; 3],
    affine: DMat4,
    rule: MaskRule,
    path: std::path::PathBuf,
    /// For [`super::MaskSource::warnings`], which looks for missing chunks only when asked (a
    /// chunk task of a Dask run opens the mask without asking).
    store: Store,
}

impl ZarrMask {
    /// The level `opts` names of the Zarr at `path`, inside where `rule` holds.
    pub fn open(path: &Path, opts: &ReadOptions, rule: MaskRule) -> Result<ZarrMask, VolumeError> {
        let fail = |e: String| VolumeError::new(path, e);
        let all = levels_inner(path).map_err(fail)?;
        let index = opts.level.unwrap_or(0);
        let level = all.get(index).ok_or_else(|| {
            fail(format!(
                "--level {index}: the image has {} levels",
                all.len()
            ))
        })?;
        super::geometry::check_affine(&level.affine, "the OME coordinate transformations")
            .map_err(fail)?;
        let store = store(path).map_err(fail)?;
        let array =
            open_array(&store, &format!("/{}", level.path.trim_matches('/'))).map_err(fail)?;
        Ok(ZarrMask {
            array,
            store,
            dims: level.dims,
            affine: level.affine,
            rule,
            path: path.to_path_buf(),
        })
    }

    /// The values of a box, converted by `f` and tested by the rule.
    fn inside<T: zarrs::array::ElementOwned + Copy + Send + Sync>(
        &self,
        subset: &ArraySubset,
        f: impl Fn(T) -> f64,
    ) -> Result<Vec<bool>, String> {
        let values: Vec<T> = self
            .array
            .retrieve_array_subset(subset)
            .map_err(|e| format!("the box {:?}: {e}", subset.to_ranges()))?;
        let mut nan = false;
        let inside = values
            .into_iter()
            .map(|v| {
                let x = f(v);
                nan |= x.is_nan();
                self.rule.holds(x)
            })
            .collect();
        if nan {
            return Err("NaN values (tricast needs finite numbers)".into());
        }
        Ok(inside)
    }
}

impl super::MaskSource for ZarrMask {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }

    fn affine(&self) -> DMat4 {
        self.affine
    }

    fn read_box(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<bool>, String> {
        let n = self.array.shape().len();
        let mut ranges = vec![0..1u64; n];
        for a in 0..3 {
            ranges[n - 1 - a] = lo[a] as u64..hi[a] as u64;
        }
        let subset = ArraySubset::new_with_ranges(&ranges);
        let dt = self.array.data_type().clone();
        let r = if dt == data_type::bool() {
            self.inside(&subset, |v: bool| f64::from(u8::from(v)))
        } else if dt == data_type::uint8() {
            self.inside(&subset, |v: u8| f64::from(v))
        } else if dt == data_type::int8() {
            self.inside(&subset, |v: i8| f64::from(v))
        } else if dt == data_type::int16() {
            self.inside(&subset, |v: i16| f64::from(v))
        } else if dt == data_type::uint16() {
            self.inside(&subset, |v: u16| f64::from(v))
        } else if dt == data_type::int32() {
            self.inside(&subset, |v: i32| f64::from(v))
        } else if dt == data_type::uint32() {
            self.inside(&subset, |v: u32| f64::from(v))
        } else if dt == data_type::int64() {
            self.inside(&subset, |v: i64| v as f64)
        } else if dt == data_type::uint64() {
            self.inside(&subset, |v: u64| v as f64)
        } else if dt == data_type::float32() {
            self.inside(&subset, |v: f32| f64::from(v))
        } else if dt == data_type::float64() {
            self.inside(&subset, |v: f64| v)
        } else {
            Err(format!(
                "unsupported Zarr data type {dt} (expected bool, an integer type or float32/float64)"
            ))
        };
        r.map_err(|e| format!("{}: {e}", self.path.display()))
    }

    fn name(&self) -> String {
        self.path.display().to_string()
    }

    fn warnings(&self) -> Vec<String> {
        missing_chunks(&self.store, &self.array, &self.path)
            .into_iter()
            .collect()
    }
}
