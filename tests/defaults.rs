//! The defaults of the core (one `impl Default` each), which the Python bindings and
//! `fiberrs._core.defaults()` expose.

use fiberrs::contact::{ContactOptions, Repulsion};
use fiberrs::elastic::FiberElasticity;
use fiberrs::system::{FiberSpec, System, SystemConfig};

#[test]
fn defaults_are_the_papers_contact_law() {
    // SPEC §3: F_R = 4 F^G at contact, R_c = 1.1 (a_i + a_j), same-fiber pairs from |i − j| ≥ 2.
    let cfg = SystemConfig::default();
    assert_eq!(cfg.viscosity, 1.0);
    assert_eq!(
        cfg.contact,
        ContactOptions {
            repulsion: Repulsion {
                strength: 4.0,
                cutoff_factor: 1.1,
            },
            fiber_obstacle: true,
            fiber_fiber: true,
            min_index_gap: 2,
        }
    );
    assert!(!cfg.planar);
    assert_eq!(cfg.mobility_reuse_distance, 0.0);
    assert!(cfg.fibers.is_empty() && cfg.obstacle_positions.is_empty());
}

#[test]
fn default_config_with_a_fiber_builds_a_system() {
    let fiber = FiberSpec {
        n_beads: 5,
        elasticity: FiberElasticity {
            radius: 0.1,
            bending_modulus: 1.0,
            stretching_modulus: 100.0,
        },
        bead_force: [0.0, -0.2, 0.0],
    };
    let sys = System::new(SystemConfig {
        fibers: vec![fiber],
        ..SystemConfig::default()
    })
    .expect("the defaults are valid");
    assert_eq!(sys.n_fiber_beads(), 5);
    assert_eq!(sys.n_obstacle_beads(), 0);
    // The empty default config is refused with a message naming the parameter.
    let err = System::new(SystemConfig::default()).unwrap_err();
    assert!(err.to_string().starts_with("fibers:"), "{err}");
}
