//! A cache hint for reads that are scattered but known ahead: the nodes a
//! sample matched, a point's slot in a counting sort. At 10⁶ map nodes such
//! reads miss every cache, and asking for them a few dozen items early lets
//! the memory work while the CPU computes.

/// How many items ahead of its use a scattered read is asked for: far
/// enough for a memory access to finish, near enough for the line to stay.
pub const AHEAD: usize = 32;

/// Asks the CPU to bring the cache line holding `item` into the caches.
/// A hint only: it reads nothing and changes no result.
#[inline(always)]
pub fn prefetch<T>(item: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of the x86_64 baseline; a prefetch dereferences
    // nothing, and the pointer comes from a reference.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>((item as *const T).cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = item;
}
