//! The memory estimate `sphturb check` prints against the engine's own count of its
//! buffers.

mod common;

#[test]
fn memory_estimate_of_check_matches_the_engine() {
    // `sphturb check` prints an estimate; the engine counts its own buffers. Forced and
    // viscous (every optional array present) and bare (none), after some steps.
    for (scene, sets) in [
        (common::forced(16), vec![]),
        (common::forced(16), vec!["particles.precision=mixed"]),
        (common::base(16, 1.0, "lattice"), vec![]),
    ] {
        let cfg = common::resolved(&scene, &sets);
        let mut sim = sphturb::sph::engine::Simulation::new(&cfg);
        for _ in 0..10 {
            sim.step().unwrap();
        }
        let est = sphturb::scene::check::memory_estimate(&cfg);
        let got = sim.memory_bytes() as f64;
        assert!(
            (est / got - 1.0).abs() < 0.25,
            "{sets:?}: estimate {est:.0} B vs engine {got:.0} B"
        );
    }
}
