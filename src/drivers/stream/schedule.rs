//! When things are due: the next checkpoint (`--checkpoint-every*`) and the next
//! report (`--every`, `--every-time`, `--every-wall`).

use super::options::StreamOptions;
use crate::drivers::rundir::CheckpointPlan;
use std::time::Instant;

/// When the next checkpoint is due.
pub(super) struct CheckpointClock {
    plan: CheckpointPlan,
    pub next_t: Option<f64>,
    next_wall: Option<Instant>,
}

impl CheckpointClock {
    pub fn new(plan: &CheckpointPlan, next_t: Option<f64>) -> Self {
        CheckpointClock {
            plan: plan.clone(),
            next_t: next_t.or(plan.every_time),
            next_wall: plan
                .every_wall_s
                .map(|s| Instant::now() + std::time::Duration::from_secs_f64(s)),
        }
    }

    pub fn due(&mut self, step: u64, t: f64) -> bool {
        let mut due = self
            .plan
            .every_steps
            .is_some_and(|k| step.is_multiple_of(k));
        if let (Some(dt), Some(next)) = (self.plan.every_time, self.next_t) {
            if t >= next {
                let mut n = next;
                while n <= t {
                    n += dt;
                }
                self.next_t = Some(n);
                due = true;
            }
        }
        if let (Some(s), Some(next)) = (self.plan.every_wall_s, self.next_wall) {
            if due || Instant::now() >= next {
                self.next_wall = Some(Instant::now() + std::time::Duration::from_secs_f64(s));
                due = true;
            }
        }
        due
    }
}

/// When the next report is due.
pub(super) struct Reporter {
    pub next_t: Option<f64>,
    next_wall: Option<Instant>,
}

impl Reporter {
    pub fn new(opts: &StreamOptions) -> Self {
        Reporter {
            next_t: None,
            next_wall: opts
                .every_wall
                .map(|s| Instant::now() + std::time::Duration::from_secs_f64(s)),
        }
    }

    pub fn due(&mut self, frames: u64, t: f64, opts: &StreamOptions) -> bool {
        if let Some(dt) = opts.every_time {
            let next = *self.next_t.get_or_insert(t + dt);
            if t >= next {
                let mut n = next;
                while n <= t {
                    n += dt;
                }
                self.next_t = Some(n);
                return true;
            }
            return false;
        }
        if let (Some(s), Some(next)) = (opts.every_wall, self.next_wall) {
            if Instant::now() >= next {
                self.next_wall = Some(Instant::now() + std::time::Duration::from_secs_f64(s));
                return true;
            }
            return false;
        }
        frames.is_multiple_of(opts.every)
    }
}
