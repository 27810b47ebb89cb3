//! The step loop does not allocate once its buffers have grown: a counting global
//! allocator around steps of a forced, viscous run.

mod common;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;
static COUNT: AtomicUsize = AtomicUsize::new(0);
static ON: AtomicBool = AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn steps_do_not_allocate_after_warm_up() {
    // The paper's method, then the artificial viscosity with the Cullen–Dehnen switch
    // and the Mach control still active (their per-step sums must not allocate either).
    let plain = common::resolved(&common::forced(12), &[]);
    let av = common::resolved(
        &common::forced(12),
        &[
            "artificial_viscosity.switch=cullen-dehnen",
            "eos.mach_control_until=1000",
        ],
    );
    // One test, so that no other test's allocations run while the counter is on.
    for cfg in [plain, av] {
        count_allocations(&cfg);
    }
}

fn count_allocations(cfg: &sphturb::scene::Resolved) {
    COUNT.store(0, Ordering::SeqCst);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    pool.install(|| {
        let mut sim = sphturb::sph::engine::Simulation::new(cfg);
        // Warm-up: buffers grow to their working size (and the ranges get rebuilt).
        for _ in 0..40 {
            sim.step().unwrap();
        }
        let rebuilds = sim.nl.rebuilds;
        ON.store(true, Ordering::SeqCst);
        for _ in 0..40 {
            sim.step().unwrap();
        }
        ON.store(false, Ordering::SeqCst);
        assert!(
            sim.nl.rebuilds > rebuilds,
            "the measured steps must include rebuilds"
        );
        let n = COUNT.load(Ordering::SeqCst);
        assert_eq!(n, 0, "{n} allocations in 40 steps");
    });
}
