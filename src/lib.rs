//! fiberrs core: flexible bead-spring fibers settling past fixed obstacles in Stokes flow
//! (Makanga, Sepahi, Duprat & Delmotte). Each module holds one part of the method:
//!
//! * [`rpy`] — RPY mobility for unequal radii (SPEC §1): blocks, dense matrix, matrix-free products;
//! * [`elastic`] — stretching and bending forces and their Jacobians (SPEC §2);
//! * [`contact`] — steric repulsion and the neighbour grid (SPEC §3);
//! * [`constraint`] — obstacle factorization and effective fiber mobility (SPEC §4);
//! * [`coplanar`] — the exact in-plane reduction of the obstacle correction for one slice (SPEC §4.2);
//! * [`flow`] — steady ambient flows past the obstacle (SPEC §11.1);
//! * [`iterative`] — block-preconditioned conjugate gradients for large obstacles (SPEC §11.3);
//! * [`system`] — a scene: right-hand side, Jacobian, force breakdown;
//! * [`wall`] — a plane no-slip wall: the Rotne–Prager–Blake mobility (SPEC §11.2);
//! * [`mobility`] — the mobility of a scene: free space or above a wall, one interface;
//! * [`linalg`] — the dense LU of scipy's Newton iterations;
//! * [`integrator`] — the Rust-native BDF integrator (diffsol), beside scipy's;
//! * [`suspension`] — several fibers: touching fibers, clusters, the block Jacobian (SPEC §11.4).
//!
//! The numerical core uses plain slices, nalgebra and faer; the Python bindings live in
//! `python.rs` behind the `python` feature.

#![warn(missing_docs)]

mod block_matrix;
pub mod constraint;
pub mod contact;
pub mod coplanar;
pub mod elastic;
pub mod error;
pub mod flow;
pub mod integrator;
pub mod iterative;
pub mod linalg;
pub mod mobility;
pub mod rpy;
pub mod suspension;
pub mod system;
pub mod wall;

#[cfg(feature = "python")]
mod python;

pub use error::{FiberError, Result};
