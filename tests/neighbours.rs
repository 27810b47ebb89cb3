//! The half list's cell ranges against brute force on random periodic
//! configurations: every pair closer than the radius listed exactly once, including
//! boxes with few cells per side (where a naive stencil would list a pair twice).
#![allow(clippy::needless_range_loop)]

use proptest::prelude::*;
use sphturb::sph::neighbours::{brute_force_neighbours, NeighbourList};
use sphturb::sph::state::Particles;

fn listed(nl: &NeighbourList, p: &Particles, r: f64) -> Vec<Vec<u32>> {
    // Neighbours of each particle by permanent id, sorted, from the half list: a
    // pair owned by both particles (or twice by one) would appear twice.
    let mut out = vec![Vec::new(); p.n];
    for i in 0..p.n {
        for j in nl.owned_within(p, i, r) {
            let (a, b) = (p.id[i], p.id[j as usize]);
            assert_ne!(a, b, "particle {a} owns itself");
            out[a as usize].push(b);
            out[b as usize].push(a);
        }
    }
    for (id, v) in out.iter_mut().enumerate() {
        let before = v.len();
        v.sort_unstable();
        v.dedup();
        assert_eq!(v.len(), before, "a pair of particle {id} is listed twice");
    }
    out
}

fn compare(n: usize, l: f64, radius: f64, seed: u64) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut p = Particles::new(n, 1.0, false, false);
    for c in 0..3 {
        for i in 0..n {
            p.x[c][i] = (rng.next_u64() as f64 / u64::MAX as f64) * l * 0.999_999;
        }
    }
    let original = p.x.clone();
    let reference = brute_force_neighbours(&original, l, radius);
    // h = radius, skin = 0: list radius exactly `radius`.
    let mut nl = NeighbourList::new(n, l, radius, 0.0);
    nl.rebuild(&mut p);
    assert_eq!(
        listed(&nl, &p, radius),
        reference,
        "n={n} l={l} r={radius} seed={seed}"
    );
    // Sorting only permutes: positions by id are unchanged.
    for c in 0..3 {
        for i in 0..n {
            assert_eq!(p.x[c][i], original[c][p.id[i] as usize]);
        }
    }
}

#[test]
fn cell_list_equals_brute_force_many_cells() {
    for seed in 0..3 {
        compare(3000, std::f64::consts::TAU, 0.9, seed);
    }
}

#[test]
fn cell_list_equals_brute_force_few_cells_per_side() {
    // L / (r/2) below 5: the 5³ stencil wraps onto itself and must be deduplicated.
    for (r, seed) in [(1.3, 1), (2.0, 2), (3.1, 3), (0.7, 4)] {
        compare(600, std::f64::consts::TAU, r, seed);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn cell_list_matches_brute_force(n in 2usize..400, r_frac in 0.02f64..0.49, seed in 0u64..1000) {
        let l = std::f64::consts::TAU;
        compare(n, l, r_frac * l, seed);
    }
}

/// The safety invariant of the parallel half-list passes (`pairs.rs`): within one
/// phase, no two blocks touch the same particle (as owner or as partner), the
/// blocks of all phases cover every particle exactly once, and any two blocks that
/// touch a common particle are joined by a dependency (the later waits for the
/// earlier), so they never run concurrently and always run in one order.
fn phases_disjoint(n: usize, radius: f64, seed: u64) -> usize {
    use sphturb::sph::neighbours::CHUNK;
    let nl = random_list(n, radius, seed);
    let s = &nl.schedule;
    let mut owned = vec![0u32; n];
    let mut touched_by: Vec<Vec<usize>> = vec![Vec::new(); n];
    for phase in 0..s.phases() {
        let mut toucher = vec![usize::MAX; n];
        for b in s.blocks(phase) {
            for &(a, e) in s.runs(b) {
                for i in a as usize..e as usize {
                    owned[i] += 1;
                    let partners = nl.chunks[i / CHUNK]
                        .of(i % CHUNK)
                        .iter()
                        .flat_map(|blk| blk.indices());
                    for j in std::iter::once(i).chain(partners) {
                        assert!(
                            toucher[j] == usize::MAX || toucher[j] == b,
                            "phase {phase}: particle {j} touched by blocks {} and {b}",
                            toucher[j]
                        );
                        toucher[j] = b;
                        if touched_by[j].last() != Some(&b) {
                            touched_by[j].push(b);
                        }
                    }
                }
            }
        }
    }
    assert!(
        owned.iter().all(|&c| c == 1),
        "a particle is not in exactly one block"
    );
    for (j, blocks) in touched_by.iter().enumerate() {
        for (k, &a) in blocks.iter().enumerate() {
            for &b in &blocks[k + 1..] {
                // Blocks are visited in number order, so a < b.
                assert!(
                    s.successors(a).contains(&(b as u32)),
                    "particle {j} touched by blocks {a} and {b}, which do not wait for each other"
                );
            }
        }
    }
    s.block_count()
}

#[test]
fn blocks_of_one_phase_touch_disjoint_particles() {
    // Cells across nc = ⌊2L/r⌋ (L = 2π): 25, 12, 8, 5 give 12 × 12, 6 × 6, 4 × 3 and 2 × 1
    // blocks; nc = 4 the single block of a box whose rows wrap onto themselves.
    for (n, r, blocks, seed) in [
        (4000, 0.5, 144, 1),
        (4000, 1.0, 36, 2),
        (3000, 1.5, 12, 3),
        (2000, 2.5, 2, 4),
        (1000, 3.0, 1, 5),
    ] {
        assert_eq!(phases_disjoint(n, r, seed), blocks, "r = {r}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn phases_are_disjoint(n in 2usize..1500, r_frac in 0.02f64..0.49, seed in 0u64..1000) {
        phases_disjoint(n, r_frac * std::f64::consts::TAU, seed);
    }
}

/// A list over `n` random particles in the box [0, 2π)³ (for the schedule and
/// traversal tests).
fn random_list(n: usize, radius: f64, seed: u64) -> NeighbourList {
    use rand::{Rng, SeedableRng};
    let l = std::f64::consts::TAU;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut p = Particles::new(n, 1.0, false, false);
    for c in 0..3 {
        for i in 0..n {
            p.x[c][i] = (rng.next_u64() as f64 / u64::MAX as f64) * l * 0.999_999;
        }
    }
    let mut nl = NeighbourList::new(n, l, radius, 0.0);
    nl.rebuild(&mut p);
    nl
}

/// Regression guard for the barrier-free traversal (`pairs.rs`): a panic in one
/// block's task must reach the caller, not leave the other worker waiting forever
/// for the block's successors.
#[test]
fn a_panic_in_a_pass_propagates_instead_of_hanging() {
    let nl = random_list(4000, 0.5, 7);
    assert!(nl.schedule.block_count() > 1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let r = pool.install(|| {
        std::panic::catch_unwind(|| {
            sphturb::sph::pairs::for_each_owner(&nl, |i, _| {
                if i == 10 {
                    panic!("deliberate");
                }
            })
        })
    });
    assert!(r.is_err(), "the panic was lost");
}

/// Two traversals of one list at the same time (the second takes the sequential
/// path): each visits every owner exactly once.
#[test]
fn concurrent_traversals_of_one_list_each_visit_every_owner() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let n = 4000;
    let nl = random_list(n, 0.5, 8);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let counts = [AtomicUsize::new(0), AtomicUsize::new(0)];
    pool.install(|| {
        rayon::join(
            || {
                for _ in 0..20 {
                    sphturb::sph::pairs::for_each_owner(&nl, |_, _| {
                        counts[0].fetch_add(1, Ordering::Relaxed);
                    })
                }
            },
            || {
                for _ in 0..20 {
                    sphturb::sph::pairs::for_each_owner(&nl, |_, _| {
                        counts[1].fetch_add(1, Ordering::Relaxed);
                    })
                }
            },
        )
    });
    for c in &counts {
        assert_eq!(c.load(Ordering::Relaxed), 20 * n);
    }
}
