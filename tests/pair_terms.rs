//! Pair terms of eqs 8 and 9 as pure functions: antisymmetry (momentum
//! conservation) and the dissipative sign of the viscous term, for all inputs.
#![allow(clippy::needless_range_loop)]

use proptest::prelude::*;
use sphturb::sph::pressure;
use sphturb::sph::viscosity::espanol_revenga;

fn v3() -> impl Strategy<Value = [f64; 3]> {
    [-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0]
}

proptest! {
    #[test]
    fn pressure_pair_is_antisymmetric_and_repulsive(rij in v3(), pi in 0.0f64..5.0, pj in 0.0f64..5.0, f in -3.0f64..-1e-3) {
        let a = pressure::pair(0.7, pi, pj, f, rij);
        let b = pressure::pair(0.7, pj, pi, f, [-rij[0], -rij[1], -rij[2]]);
        for k in 0..3 {
            prop_assert_eq!(a[k], -b[k]);
        }
        // Positive pressure pushes i away from j: a · r_ij ≥ 0.
        prop_assert!(a[0] * rij[0] + a[1] * rij[1] + a[2] * rij[2] >= 0.0);
    }

    #[test]
    fn viscous_pair_is_antisymmetric_and_dissipative(rij in v3(), vij in v3(), coef in 1e-4f64..2.0, f in -3.0f64..-1e-3) {
        let r2 = rij[0] * rij[0] + rij[1] * rij[1] + rij[2] * rij[2];
        prop_assume!(r2 > 1e-6);
        let a = espanol_revenga::pair(coef, f, rij, r2, vij);
        let b = espanol_revenga::pair(coef, f, [-rij[0], -rij[1], -rij[2]], r2, [-vij[0], -vij[1], -vij[2]]);
        for k in 0..3 {
            prop_assert_eq!(a[k], -b[k]);
        }
        // The pair's power, m (v_i·a_i + v_j·a_j) = m v_ij·a_ij, never adds energy.
        prop_assert!(a[0] * vij[0] + a[1] * vij[1] + a[2] * vij[2] <= 0.0);
    }
}
