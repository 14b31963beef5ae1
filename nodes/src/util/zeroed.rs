//! Zeroed bulk memory (voxel buffers, images) that faults in cheaply.
//!
//! Memory fresh from the system reads as the shared zero page until written, so
//! accumulating into it (`SlabMut::add` reads first) takes a copy-on-write fault per page,
//! and each of those interrupts the other threads to flush their TLBs. Small buffers (a
//! sparse block) are written with zeros, which faults their pages in ready to write.
//! Large ones (a dense buffer, mostly empty space as often as not; a decoded image) are
//! left to fault in on use, in 2 MB pages where the kernel gives them: a fault per 2 MB,
//! not per 4 KB, no memory for untouched parts, and fewer TLB misses.

/// 2 MB, the size of a transparent huge page.
const HUGE: usize = 2 << 20;

/// `n` zero values (of a type whose zero is all-zero bytes).
pub fn zeroed<T: bytemuck::Pod>(n: usize) -> Vec<T> {
    if n.saturating_mul(std::mem::size_of::<T>()) < 2 * HUGE {
        let mut v = Vec::with_capacity(n);
        v.resize(n, T::zeroed());
        return v;
    }
    let v = vec![T::zeroed(); n];
    advise_huge_pages(bytemuck::cast_slice(&v));
    v
}

/// Asks for transparent huge pages over the 2 MB-aligned part of `bytes` (Linux; a hint
/// the kernel may ignore, and a no-op elsewhere).
fn advise_huge_pages(bytes: &[u8]) {
    #[cfg(target_os = "linux")]
    {
        let start = (bytes.as_ptr() as usize).next_multiple_of(HUGE);
        let end = (bytes.as_ptr() as usize + bytes.len()) / HUGE * HUGE;
        if end > start {
            // SAFETY: the range lies inside `bytes`' allocation; MADV_HUGEPAGE changes
            // how its pages are backed, never their contents.
            unsafe { libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE) };
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = bytes;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both ways of making zeros (written below 4 MB, left to the kernel above, with
    /// huge pages asked for) give exactly n zeros.
    #[test]
    fn zeroed_values_are_n_zeros() {
        for n in [0, 1, 4096, (1 << 18) - 1, 1 << 18, 3 << 18] {
            let v = zeroed::<[f32; 3]>(n);
            assert_eq!(v.len(), n);
            assert!(v.iter().all(|x| x.map(f32::to_bits) == [0; 3]), "n = {n}");
        }
        assert!(zeroed::<[f32; 4]>(1 << 20).iter().all(|x| *x == [0.0; 4]));
    }
}
