//! Stage `prefix_sum`: exclusive prefix sum of u32 counts, the middle step of
//! every count → prefix-sum → write pass that keeps GPU output deterministic.
//!
//! Shader: `shaders/prefix_sum.wgsl` (blocks of 1024, scanned recursively);
//! [`prefix_sum`] is its CPU mirror.

/// Replaces `data` by its exclusive prefix sum (wrapping, as u32 arithmetic
/// on the GPU; the batch driver sizes its chunks so that nothing wraps).
pub fn prefix_sum(data: &mut [u32]) {
    let mut total = 0u32;
    for x in data.iter_mut() {
        let v = *x;
        *x = total;
        total = total.wrapping_add(v);
    }
}
