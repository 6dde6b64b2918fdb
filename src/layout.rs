//! Buffer layouts shared by the CPU reference path and the GPU shaders.
//!
//! Every struct that crosses to the GPU is defined here once, as a
//! `#[repr(C)]` [`bytemuck::Pod`] type made only of 32-bit scalars (no
//! `vec3`, whose 16-byte alignment would add hidden padding).
//!
//! **Keep in sync with `shaders/layout.wgsl`**: the same structs, the same
//! field order, the same sizes. `tests/gpu_stages.rs` checks member names,
//! offsets, types and sizes against naga's reflection of the WGSL.

use bytemuck::{Pod, Zeroable};

/// One map node, ready for matching and voting.
///
/// Positions are relative to the localizer's map origin so that f32 keeps
/// millimetre precision even for maps far from their frame's origin.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct MapNode {
    /// Position x relative to the map origin (m).
    pub px: f32,
    /// Position y relative to the map origin (m).
    pub py: f32,
    /// Position z relative to the map origin (m).
    pub pz: f32,
    /// cos θ_j, θ_j the heading of the horizontal field.
    pub hx: f32,
    /// sin θ_j.
    pub hy: f32,
    /// Feature |m_xy| (µT).
    pub fxy: f32,
    /// Feature m_z (µT).
    pub fz: f32,
    /// Padding to 32 bytes.
    pub pad: f32,
}

/// One down-sampled input measurement of a window, ready for matching.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Sample {
    /// Position x relative to the window's barycentre, in `a` (m).
    pub px: f32,
    /// Position y relative to the window's barycentre (m).
    pub py: f32,
    /// Position z relative to the window's barycentre (m).
    pub pz: f32,
    /// cos θ_i, θ_i the heading of the horizontal field in `a`.
    pub hx: f32,
    /// sin θ_i.
    pub hy: f32,
    /// Feature |m_xy| (µT).
    pub fxy: f32,
    /// Feature m_z (µT).
    pub fz: f32,
    /// Adaptive matching radius δ_i in feature space (µT).
    pub delta: f32,
}

/// One pose vote `T̃ = (t, ψ)`, stored as the translation and `(cos ψ, sin ψ)`
/// so that no trigonometry is needed on either side.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Vote {
    /// Translation x in the map-origin frame (m).
    pub x: f32,
    /// Translation y (m).
    pub y: f32,
    /// Translation z (m).
    pub z: f32,
    /// cos ψ.
    pub c: f32,
    /// sin ψ.
    pub s: f32,
}
