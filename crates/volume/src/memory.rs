//! The bricked storage's memory: zeroed `u16`s in an anonymous mapping that the OS is asked to back with huge
//! pages.
//!
//! The render core reads voxels of bricks all over the volume (a brick pass's samples, then the next brick's),
//! so with 4 KiB pages most of its gathers need a page-table walk: the second-level TLB of the Zen 5 CPU
//! measured holds 16 MiB of 4 KiB pages, against 151 MB for the chest CT. 2 MiB pages cover it with 76
//! entries. On the chest CT, `ct-bone` at step 5, one thread, the frames took 7–9% fewer stage cycles with
//! them; at step 0.5, where a brick's many samples share its pages, the difference was within the noise
//! (2026-12-24, Zen 5, Linux with transparent huge pages on request, `madvise`). The bytes are the same, so
//! are the images. Sparsely written storage commits more: a written voxel commits its 2 MiB page.

use std::ops::{Deref, DerefMut};

/// Zeroed voxel storage, `len` values (see the module docs).
///
/// # Invariants
/// `map.len()` is even (two bytes per value); the mapping is page-aligned, so its bytes are aligned for `u16`.
pub(crate) struct Voxels {
    map: memmap2::MmapMut,
}

impl Voxels {
    /// `len` zeroed values. The memory is only committed as it is written (as `calloc`'s).
    pub fn zeroed(len: usize) -> std::io::Result<Self> {
        let bytes = len
            .checked_mul(2)
            .ok_or_else(|| std::io::Error::other("storage size overflows"))?;
        let map = memmap2::MmapMut::map_anon(bytes)?;
        // A hint: where the OS has no huge pages for it, the mapping keeps small ones.
        #[cfg(target_os = "linux")]
        let _ = map.advise(memmap2::Advice::HugePage);
        Ok(Self { map })
    }
}

impl Deref for Voxels {
    type Target = [u16];
    fn deref(&self) -> &[u16] {
        bytemuck::cast_slice(&self.map)
    }
}

impl DerefMut for Voxels {
    fn deref_mut(&mut self) -> &mut [u16] {
        bytemuck::cast_slice_mut(&mut self.map)
    }
}

impl std::fmt::Debug for Voxels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Voxels").field("len", &self.len()).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeroed_values_read_and_write() {
        let mut v = Voxels::zeroed(3 * 32768 + 5).unwrap();
        assert_eq!(v.len(), 3 * 32768 + 5);
        assert!(v.iter().all(|&x| x == 0));
        v[7] = 0xbeef;
        let last = v.len() - 1;
        v[last] = 1;
        assert_eq!((v[7], v[last], v[8]), (0xbeef, 1, 0));
    }
}
