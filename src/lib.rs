//! # maght — the Magnetic Hough Transform for indoor place recognition
//!
//! Given a magnetic map (field vectors on a lattice in a gravity frame `w`)
//! and recordings (odometry poses in their own gravity frame `a` plus
//! magnetometer samples), maght finds for every input trajectory (a window
//! of a recording) the 4-DoF transform `T_wa = (x, y, z, yaw)`, or reports
//! that it found none. The algorithm is MagHT (Abdul Raouf et al.), whose
//! steps give the modules their names:
//!
//! - [`recording`]: odometry interpolation, gravity-frame fields, smoothing,
//!   spatial down-sampling and windows;
//! - [`features`]: yaw-invariant features `(|m_xy|, m_z)`, adaptive matching
//!   radius, k-d tree range search;
//! - [`vote`]: one pose vote per matched pair;
//! - [`cluster`]: DBSCAN on the votes mapped into R⁵;
//! - [`estimate`]: the centroid of the largest cluster;
//! - [`refine`]: least-squares refinement of that centroid on the field
//!   residuals (beyond the paper, which names it as future work);
//! - [`confidence`]: a calibrated probability that a window is correct, and
//!   the rejection of unlikely ones (beyond the paper, which names it as
//!   future work);
//! - [`localizer`]: all of the above for batches of windows;
//! - [`gpu`]: the same batch on a GPU (wgpu compute shaders), with equal results.
//!
//! [`pf`] is the particle-filter baseline the paper compares MagHT against
//! (Solin et al. 2016, section IV-C); [`align`] finds the transform between
//! two maps of the same building with MagHT.
//!
//! File formats are in [`io`], evaluation in [`eval`], simulated buildings,
//! maps and recordings with ground truth in [`sim`].

pub mod align;
pub mod batch;
pub mod bench;
pub mod cluster;
pub mod confidence;
pub mod error;
pub mod estimate;
pub mod eval;
pub mod experiment;
pub mod features;
pub mod fixtures;
pub mod gpu;
pub mod io;
pub mod layout;
pub mod localizer;
pub mod mag_bias;
pub mod map;
pub mod params;
pub mod pf;
pub mod plot;
pub mod recording;
pub mod refine;
pub mod sim;
pub mod trajectory;
pub mod transform;
pub mod vote;

pub use error::{Error, Result};
pub use localizer::{Backend, Localizer, PreparedWindow, WindowResult};
pub use map::MagneticMap;
pub use params::Params;
pub use transform::GravityTransform;
