//! Simulation of magnetic fields, buildings and recordings with ground truth.

pub mod field;
