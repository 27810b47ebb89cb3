//! The same scene and seed give bit-identical results with 1 and with 2 threads.
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::sph::engine::Simulation;

fn final_state(threads: usize, seed: u64, precision: &str) -> (Vec<u64>, f64) {
    let cfg = common::resolved(
        &common::forced(12),
        &[
            &format!("seed={seed}"),
            "forcing.fc=0.002",
            &format!("particles.precision={precision}"),
        ],
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut sim = Simulation::new(&cfg);
        for _ in 0..120 {
            sim.step().unwrap();
        }
        let (x, v) = sim.state_by_id();
        let bits = x
            .iter()
            .chain(v.iter())
            .flat_map(|c| c.iter().map(|f| f.to_bits()))
            .collect();
        (bits, sim.budget.injected)
    })
}

#[test]
fn one_and_two_threads_give_bit_identical_states() {
    let (a, ea) = final_state(1, 11, "f64");
    let (b, eb) = final_state(2, 11, "f64");
    assert!(a == b, "states differ between 1 and 2 threads");
    assert_eq!(ea.to_bits(), eb.to_bits());
    // A different seed gives a different state, so the comparison can fail.
    let (c, _) = final_state(2, 12, "f64");
    assert!(a != c, "the seed must matter");
}

#[test]
fn mixed_precision_is_bit_identical_with_one_and_two_threads() {
    let (a, ea) = final_state(1, 11, "mixed");
    let (b, eb) = final_state(2, 11, "mixed");
    assert!(
        a == b,
        "mixed-precision states differ between 1 and 2 threads"
    );
    assert_eq!(ea.to_bits(), eb.to_bits());
    // The f32 pair arithmetic does change the trajectory (the option does something).
    let (c, _) = final_state(1, 11, "f64");
    assert!(a != c, "mixed and f64 runs should differ in round-off");
}
