//! A counting global allocator: live and peak heap bytes of the whole process, so that the fuzzer can report
//! (and its tests bound) what the worst input made the readers allocate.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Forwards to the system allocator; counts bytes.
pub struct Counting;

#[global_allocator]
static GLOBAL: Counting = Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards to `System` with the caller's pointer and layout unchanged; the counters are
// plain atomics that never allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: the caller upholds `alloc`'s contract for `l`.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
        // SAFETY: `p` was returned by this allocator (hence `System`) for layout `l`.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new_size: usize) -> *mut u8 {
        if new_size >= l.size() {
            let now = LIVE.fetch_add(new_size - l.size(), Ordering::Relaxed) + new_size - l.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        } else {
            LIVE.fetch_sub(l.size() - new_size, Ordering::Relaxed);
        }
        // SAFETY: `p` came from this allocator with layout `l`; the caller upholds `realloc`'s contract.
        unsafe { System.realloc(p, l, new_size) }
    }
}

/// Heap bytes live now.
pub fn live() -> usize {
    LIVE.load(Ordering::Relaxed)
}

/// Resets the peak to what is live now; returns the previous peak.
pub fn reset_peak() -> usize {
    PEAK.swap(live(), Ordering::Relaxed)
}

/// The highest live byte count since the last [`reset_peak`].
pub fn peak() -> usize {
    PEAK.load(Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    /// Other tests of this binary allocate and free on other threads meanwhile, so the counts are bounded
    /// from below by what this test holds, not compared with a count taken before (which such a free can
    /// undercut: it failed so once in CI).
    #[test]
    fn counts_an_allocation_against_the_system_allocator() {
        super::reset_peak();
        let v = vec![1u8; 10 << 20];
        assert!(super::live() >= 10 << 20);
        let mut w = v.clone();
        w.resize(20 << 20, 2);
        // Both held: 30 MiB live at least, and the peak never below what is live.
        let live = super::live();
        assert!(live >= 30 << 20, "{live}");
        assert!(super::peak() >= live.min(30 << 20));
        assert_eq!(w[(20 << 20) - 1], 2);
        drop((v, w));
    }
}
