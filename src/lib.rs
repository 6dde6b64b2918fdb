//! # maght — the Magnetic Hough Transform for indoor place recognition
//!
//! Given a magnetic map (field vectors on a lattice in a gravity frame `w`)
//! and recordings (odometry poses in their own gravity frame `a` plus
//! magnetometer samples), maght finds for every input trajectory (a window
//! of a recording) the 4-DoF transform `T_wa = (x, y, z, yaw)`, or reports
//! that it found none, and how sure it is. The algorithm is MagHT (Abdul
//! Raouf, Gay-Bellile, Bourgeois, Joly and Paljic), whose steps give the
//! modules their names.
//!
//! ```
//! use maght::sim::room::{dipole_field, lattice_map, random_transform, to_odometry, walk};
//! use maght::sim::sensor::ideal_magnetometer;
//! use maght::{BatchLocalizer, Localizer, Params, Recording};
//! use nalgebra::UnitQuaternion;
//!
//! // A 20 m room with steel in its slabs, mapped on the paper's lattice,
//! // and a one-minute walk recorded by odometry in a frame of its own.
//! let field = dipole_field(1, 20.0, 40);
//! let map = lattice_map(&field, 20.0, (0.75, 1.75), 0.5);
//! let truth = walk(1, 20.0, 60.0, 30.0);
//! let odometry = to_odometry(&truth, &random_transform(1, 50.0));
//! let mag = ideal_magnetometer(&field, &truth, 100.0);
//!
//! let params = Params::default();
//! let localizer = Localizer::new(&map, &params)?;
//! let identity = UnitQuaternion::identity();
//! let recording = Recording::new(&odometry, &mag, &identity, params.lambda, "walk".as_ref())?;
//! let results = localizer.locate_recording(&recording)?; // decided, one per window
//! let found = results.iter().filter(|r| r.pose.is_some()).count();
//! assert!(found * 2 > results.len(), "{found} of {} windows", results.len());
//! # Ok::<(), maght::Error>(())
//! ```
//!
//! # Layers
//!
//! Each module imports only from the layers above it in this list
//! (`tests/architecture.rs` checks it; `docs/architecture.md` draws it):
//!
//! 1. basic types: [`error`], [`validate`], [`stats`], [`transform`],
//!    [`trajectory`], [`layout`], [`prefetch`];
//! 2. data: [`map`] (the BCO lattice, field models, the Gaussian-process map
//!    builder), [`recording`] (odometry at magnetometer times, λ-bins,
//!    windows) and [`mag_bias`] (the magnetometer's offset from the
//!    recording itself, `--mag-bias auto`'s first step);
//! 3. the paper's stages: [`features`] (`(|m_xy|, m_z)`, adaptive radius δ,
//!    range search), [`vote`], [`cluster`] (DBSCAN in R⁵), [`estimate`]
//!    (centroid of the largest cluster), [`refine`] (least squares on the
//!    field residuals, beyond the paper) and [`confidence`] (the probability
//!    that a window is correct and its calibration, beyond the paper);
//! 4. [`params`], the [`localizer`] with its one entry point
//!    ([`BatchLocalizer::locate_recording`]) and its decision step, the
//!    [`gpu`] backend (feature `gpu`), the choice between them
//!    ([`backend`]) and [`bias_refine`] (`--mag-bias auto`'s map step);
//! 5. file formats ([`io`]), evaluation ([`eval`]), the particle-filter
//!    baseline ([`pf`], Solin et al. 2016, the paper's section IV-C),
//!    multi-map alignment ([`align`]), bulk relocalization ([`batch`]) and
//!    its split over the tasks of a cluster job ([`shard`]);
//! 6. the building simulator ([`sim`], feature `sim`);
//! 7. applications: throughput benchmarks ([`bench`]), the paper's
//!    experiments ([`experiment`]), plots ([`plot`], feature `plot`), test
//!    utilities ([`testkit`], feature `testkit`), and the `maght` binary
//!    (feature `cli`).
//!
//! # Cargo features
//!
//! `gpu` (wgpu compute shaders), `sim`, `plot` and `cli` are on by default;
//! `cargo build --no-default-features` builds the CPU library alone.
//! `testkit` adds the tests' scenarios.

#![warn(missing_docs)]

pub mod align;
pub mod backend;
pub mod batch;
#[cfg(feature = "sim")]
pub mod bench;
pub mod bias_refine;
pub mod cluster;
pub mod confidence;
pub mod error;
pub mod estimate;
pub mod eval;
#[cfg(all(feature = "sim", feature = "plot"))]
pub mod experiment;
pub mod features;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod io;
#[doc(hidden)]
pub mod layout;
pub mod localizer;
pub mod mag_bias;
pub mod map;
pub mod params;
pub mod pf;
#[cfg(feature = "plot")]
pub mod plot;
pub mod prefetch;
pub mod recording;
pub mod refine;
pub mod shard;
#[cfg(feature = "sim")]
pub mod sim;
pub mod stats;
#[cfg(feature = "testkit")]
pub mod testkit;
pub mod trajectory;
pub mod transform;
pub mod validate;
pub mod vote;

pub use backend::Backend;
pub use error::{Error, Result};
pub use localizer::{BatchLocalizer, Candidate, Localizer, PreparedWindow, WindowResult};
pub use map::MagneticMap;
pub use params::Params;
pub use recording::{MagSample, Recording, WindowSpec};
pub use trajectory::{StampedPose, Trajectory};
pub use transform::GravityTransform;

/// The README's Rust examples, run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
