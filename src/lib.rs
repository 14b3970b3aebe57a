//! fiberrs core: flexible bead-spring fibers settling past fixed obstacles in Stokes flow
//! (Makanga, Sepahi, Duprat & Delmotte). Each module holds one part of the method; the list
//! goes from the bottom of the dependency graph up (a module uses only modules above it in
//! this list, checked by `tests/architecture.rs`):
//!
//! * [`error`] — the error type of every fallible entry point;
//! * [`simd`] — CPU detection (once), the `FIBERRS_ISA` override and the SIMD dispatch: the
//!   [`simd::Isa`] every vector kernel runs on, the arithmetic of each compiled version, the
//!   shared intrinsics;
//! * [`cell`] — a periodic cell: lattice, reciprocal vectors, images (SPEC §12.1);
//! * `block_matrix` — the block-diagonal Newton matrices of the integrator (crate-private);
//! * [`contact`] — steric repulsion (SPEC §3) and the pair search: neighbour grid, Verlet
//!   lists, a scene's fiber–obstacle and fiber–fiber pairs;
//! * [`linalg`] — the dense LU of the Newton iterations (scipy's and the integrator's);
//! * [`rpy`] — RPY mobility for unequal radii (SPEC §1): blocks, dense matrix, matrix-free
//!   products;
//! * [`spectral`] — spectral Ewald: the wave-space sum of the periodic mobility on an FFT grid
//!   (SPEC §12.2);
//! * [`periodic`] — the periodic RPY mobility for unequal radii: the Ewald split, its dense
//!   matrix and products (SPEC §12.2);
//! * [`elastic`] — stretching and bending forces and their Jacobians (SPEC §2);
//! * [`suspension`] — several fibers: touching fibers, clusters, the block Jacobian (SPEC §11.4);
//! * [`wall`] — a plane no-slip wall: the Rotne–Prager–Blake correction (SPEC §11.2);
//! * [`flow`] — steady ambient flows past the obstacle (SPEC §11.1);
//! * [`coplanar`] — the exact in-plane reduction of the obstacle correction for one slice
//!   (SPEC §4.2);
//! * [`mobility`] — the mobility of a scene, free space or above a wall, one interface (and the
//!   validated wall products);
//! * [`dense`] — dense Cholesky solves of a bead set's mobility and the packed symmetric
//!   inverse;
//! * [`iterative`] — block-preconditioned conjugate gradients for large obstacles (SPEC §11.3)
//!   and the GMRES refinement of large Newton solves;
//! * [`constraint`] — obstacle factorization and effective fiber mobility (SPEC §4);
//! * [`system`] — a scene: right-hand side, Jacobian, force breakdown;
//! * [`integrator`] — the Rust-native BDF integrator (diffsol), beside scipy's: set-up,
//!   stepping, frame output, the Newton solves;
//! * [`brownian`] — Brownian motion (SPEC §13): the noise with held obstacles (Cholesky or
//!   Lanczos), the drift by random finite differences, the linearly implicit stochastic step;
//! * `python` — the bindings (`fiberrs._core`, behind the `python` feature): `mod.rs` the
//!   module, `convert.rs` the conversion of arrays and dicts, `errors.rs` the exceptions,
//!   `system.rs` the `System` class, `kernels.rs` the free functions.
//!
//! The numerical core uses plain slices, nalgebra and faer; no binding code outside `python/`.

#![warn(missing_docs)]

mod block_matrix;
pub mod brownian;
pub mod cell;
pub mod constraint;
pub mod contact;
pub mod coplanar;
pub mod dense;
pub mod elastic;
pub mod error;
pub mod flow;
pub mod integrator;
pub mod iterative;
pub mod linalg;
pub mod mobility;
pub mod periodic;
pub mod rpy;
pub mod simd;
pub mod spectral;
pub mod suspension;
pub mod system;
pub mod wall;

#[cfg(feature = "python")]
mod python;

pub use error::{FiberError, Result};
