//! Masks read box by box, for chunked preprocessing (`field::chunked`): a mask in memory, or a
//! Zarr array read chunk by chunk (`zarr::ZarrMask`), so the whole mask need not be held.

use super::Mask;
use glam::DMat4;

/// A mask that can be read one box at a time.
pub trait MaskSource: Sync {
    /// Voxels along x, y, z.
    fn dims(&self) -> [usize; 3];
    /// Voxel index → world.
    fn affine(&self) -> DMat4;
    /// Whether each voxel of the box `lo .. hi` (exclusive; within [`dims`](Self::dims)) is
    /// inside, x fastest.
    fn read_box(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<bool>, String>;
    /// What the mask came from, for messages.
    fn name(&self) -> String;
    /// What its reader should tell the user once (e.g. missing Zarr chunks).
    fn warnings(&self) -> Vec<String> {
        Vec::new()
    }
}

impl MaskSource for Mask {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }

    fn affine(&self) -> DMat4 {
        self.affine
    }

    fn read_box(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Vec<bool>, String> {
        let mut out = Vec::with_capacity((0..3).map(|a| hi[a] - lo[a]).product());
        for k in lo[2]..hi[2] {
            for j in lo[1]..hi[1] {
                let row = self.index(lo[0], j, k);
                out.extend_from_slice(&self.inside[row..row + hi[0] - lo[0]]);
            }
        }
        Ok(out)
    }

    fn name(&self) -> String {
        "the mask".into()
    }
}
