//! The SIMD path the integration tests run on: `FIBERRS_ISA` (e.g. `FIBERRS_ISA=portable cargo
//! test`, as CI runs it) selects the kernels of every entry point that does not name one, so a
//! run with it set really runs that path; unset, the best the CPU has. The comparison of every
//! vector kernel with the portable one is in the unit tests of each kernel's module
//! (`cargo test --lib`), over every path the CPU runs, whatever `FIBERRS_ISA` says.

use fiberrs::mobility::Mobility;
use fiberrs::simd::{active, detected, isa_from_env, parse_isa, Isa};

#[test]
fn the_environment_selects_the_kernels_of_every_default_entry_point() {
    match std::env::var("FIBERRS_ISA") {
        Ok(value) if !value.is_empty() => match parse_isa(&value) {
            Ok(isa) => {
                assert_eq!(isa_from_env(), Ok(isa));
                assert_eq!(active(), isa);
                assert_eq!(Mobility::new(1.0, None).unwrap().isa(), isa);
            }
            Err(e) => {
                // Refused everywhere a scene or a mobility is built, never clamped.
                assert_eq!(isa_from_env(), Err(e.clone()));
                assert_eq!(Mobility::new(1.0, None).unwrap_err(), e);
            }
        },
        _ => {
            assert_eq!(active(), detected());
            assert_eq!(Mobility::new(1.0, None).unwrap().isa(), detected());
        }
    }
    eprintln!("kernels: {}", active());
}

#[test]
fn a_mobility_refuses_a_path_this_cpu_cannot_run() {
    for isa in Isa::ALL {
        let m = Mobility::with_isa(1.0, None, isa);
        assert_eq!(m.is_ok(), isa.supported(), "{isa}");
    }
}
