//! One run split into R domains (slabs along z, `domain.rs`), stepped in lock step
//! with ghost exchanges: the algorithm of a domain-decomposed run (issue 16, item 2),
//! here with the R domains in one process and the exchanges as copies. An MPI
//! transport would replace the copies by messages of the same buffers; it is not
//! built yet (docs/ensembles.md, "Domain decomposition").
//!
//! Each domain is a [`Simulation`] of its owned particles and its ghosts (owned by
//! another domain, within r_list = h + skin of the slab at the last rebuild), in the
//! whole periodic box. One step, as `Simulation::step` with the exchanges between
//! its phases:
//!
//! 1. Δt: the adaptive bound from the extremes of every domain's owned particles
//!    (joined exactly: maxima), so the whole run's;
//! 2. the forcing (eq 10) at every particle, its mean removed over the owned
//!    particles of all domains (one sum in domain order), ghosts' force zero;
//! 3. kick ½Δt; ghosts' v ← their owners' (the exchange of v_{n+½}); drift — the
//!    ghosts' x then equal their owners' bit for bit, with no exchange of x;
//! 4. when any particle has moved more than half the skin, every domain's owned
//!    particles are gathered and split again by position (migration), and each
//!    domain rebuilds its list; otherwise the ghost sets stand (the skin's
//!    guarantee: a partner within h of an owned particle now was within r_list of
//!    the slab at the rebuild);
//! 5. density (eq 6) in each domain; ghosts' ρ and α ← their owners';
//! 6. pressure and pair forces (eqs 8, 9, the artificial viscosity), α's switch
//!    update; ghosts' accelerations zeroed (they are incomplete);
//! 7. the forcing at the new positions (mean removed as in 2), kick ½Δt.
//!
//! Every owned particle then sees the same partners as in the undecomposed run, so
//! ρ and a agree with it to round-off (the pair sums add in another order):
//! `tests/decomposed.rs` checks R = 2, 3 against R = 1 to 1e-12 relative, and R = 1
//! against `Simulation::step` bit for bit. The work sums of the budget run over
//! owned particles only (ghosts carry no force). Not yet decomposed, and refused:
//! the Mach control (its v′² would be a sum over domains) and mixed precision; the
//! artificial viscosity's pair power (its pairs across a cut are evaluated in both
//! domains), so the decomposed run keeps no `av_dissipated`.

use super::domain::Slabs;
use super::engine::Simulation;
use super::forcing::kida_orszag::subtract_mean;
use super::integrator::{drift, kick, Extremes, KickWork};
use super::neighbours::NeighbourList;
use super::state::Particles;
use crate::error::{SceneError, Unstable};
use crate::scene::Precision;

/// R domains of one run.
pub struct Decomposed {
    /// Domain r's particles: owned and ghosts, in its list's cell order.
    pub parts: Vec<Simulation>,
    slabs: Slabs,
    /// Per domain, per local particle: whether it is a ghost.
    ghost: Vec<Vec<bool>>,
    /// Per domain: (local index of a ghost, owner domain, owner's local index).
    links: Vec<Vec<(u32, u32, u32)>>,
    /// Particles in the run.
    pub n: usize,
    pub t: f64,
    pub step: u64,
    /// Work of the forcing and of the viscous force over all owned particles.
    pub injected: f64,
    pub viscous_work: f64,
    /// Re-splits so far (each one a migration and a list rebuild in every domain).
    pub resplits: u64,
    /// f64 values copied into ghosts so far (the messages an MPI run would send).
    pub exchanged_values: u64,
    kick_scratch: Vec<KickWork>,
    buffer: Vec<f64>,
}

impl Decomposed {
    /// `sim`'s state split into `ranks` slabs of equal height.
    pub fn new(sim: &Simulation, ranks: usize) -> Result<Decomposed, SceneError> {
        if sim.mach.is_some() {
            return Err(SceneError::invalid(
                "eos.mach_control_until",
                sim.cfg.scene.eos.mach_control_until.unwrap_or(0.0),
                "no Mach control in a decomposed run yet (its v′² is a sum over domains)",
            ));
        }
        if sim.cfg.scene.particles.precision != Precision::F64 {
            return Err(SceneError::invalid(
                "particles.precision",
                "mixed",
                "\"f64\" in a decomposed run",
            ));
        }
        let halo = sim.cfg.h + sim.cfg.scene.time.skin * sim.cfg.dx;
        let slabs = Slabs::uniform(sim.cfg.l, ranks, halo)?;
        let mut d = Decomposed {
            parts: vec![sim.clone()],
            slabs,
            ghost: Vec::new(),
            links: Vec::new(),
            n: sim.p.n,
            t: sim.t,
            step: sim.step,
            injected: sim.budget.injected,
            viscous_work: sim.budget.viscous_work,
            resplits: 0,
            exchanged_values: 0,
            kick_scratch: Vec::new(),
            buffer: Vec::new(),
        };
        d.split(&sim.p, ranks);
        // The list rebuild of the split reorders the state but not the
        // accelerations (a step recomputes them right after its rebuild): the
        // initial state's forces are evaluated again in every domain.
        d.forces();
        Ok(d)
    }

    /// Density, the ghosts' ρ and α, pressure and pair forces in every domain;
    /// the ghosts' accelerations zeroed.
    fn forces(&mut self) {
        for part in &mut self.parts {
            part.density_pass();
        }
        if self.parts[0].p.av() {
            self.exchange(|p| vec![&mut p.rho, &mut p.alpha]);
        } else {
            self.exchange(|p| vec![&mut p.rho]);
        }
        for (part, ghost) in self.parts.iter_mut().zip(&self.ghost) {
            part.force_pass();
            zero_where(&mut part.p.acc_p, ghost);
            if part.p.viscous() {
                zero_where(&mut part.p.acc_v, ghost);
            }
        }
    }

    pub fn ranks(&self) -> usize {
        self.slabs.ranks()
    }

    /// Splits the particles `whole` into the domains (owned first, then ghosts,
    /// before each domain's list sorts them), rebuilds every list and the maps.
    fn split(&mut self, whole: &Particles, ranks: usize) {
        let sets = self.slabs.split(&whole.x[2]);
        // The engine state every domain shares (configuration, EOS, forcing, budget),
        // without the old domain's particles and list, which each new domain replaces.
        let mut template = self.parts.pop().expect("a domain");
        self.parts.clear();
        template.p = Particles::concat(&[(whole, &[])]);
        template.nl = NeighbourList::with_width(0, template.cfg.l, template.cfg.h, 0.0, 8);
        let mut owner_of_id = vec![u32::MAX; self.n];
        let mut parts = Vec::with_capacity(ranks);
        for (r, set) in sets.iter().enumerate() {
            for &i in &set.owned {
                owner_of_id[whole.id[i as usize] as usize] = r as u32;
            }
            let idx: Vec<u32> = set.owned.iter().chain(&set.ghosts).copied().collect();
            let mut part = template.clone();
            part.p = Particles::concat(&[(whole, &idx)]);
            let cfg = &part.cfg;
            part.nl = NeighbourList::with_width(
                part.p.n,
                cfg.l,
                cfg.h,
                cfg.scene.time.skin * cfg.dx,
                cfg.scene.particles.precision.block_width(),
            );
            part.nl.rebuild(&mut part.p);
            if let Some(f) = part.forcing.as_mut() {
                f.locate(&part.p.x);
            }
            parts.push(part);
        }
        // Where each owned particle now sits, then every ghost's source.
        let mut local_of_id = vec![u32::MAX; self.n];
        self.ghost = parts
            .iter()
            .enumerate()
            .map(|(r, part)| {
                part.p
                    .id
                    .iter()
                    .enumerate()
                    .map(|(i, &id)| {
                        let own = owner_of_id[id as usize] == r as u32;
                        if own {
                            local_of_id[id as usize] = i as u32;
                        }
                        !own
                    })
                    .collect()
            })
            .collect();
        self.links = parts
            .iter()
            .zip(&self.ghost)
            .map(|(part, ghost)| {
                part.p
                    .id
                    .iter()
                    .zip(ghost)
                    .enumerate()
                    .filter(|(_, (_, &g))| g)
                    .map(|(i, (&id, _))| {
                        (i as u32, owner_of_id[id as usize], local_of_id[id as usize])
                    })
                    .collect()
            })
            .collect();
        // Ghost accelerations and forces are incomplete or copies: zero, so that
        // they add no work to the budget's sums.
        for (part, ghost) in parts.iter_mut().zip(&self.ghost) {
            zero_where(&mut part.p.acc_p, ghost);
            if part.p.viscous() {
                zero_where(&mut part.p.acc_v, ghost);
            }
            if part.p.forced() {
                zero_where(&mut part.p.force, ghost);
            }
        }
        self.parts = parts;
    }

    /// Every domain's owned particles, in domain order (ids in any order).
    pub fn gather(&self) -> Particles {
        let owned: Vec<Vec<u32>> = self
            .ghost
            .iter()
            .map(|g| (0..g.len() as u32).filter(|&i| !g[i as usize]).collect())
            .collect();
        let sources: Vec<(&Particles, &[u32])> = self
            .parts
            .iter()
            .zip(&owned)
            .map(|(part, idx)| (&part.p, &idx[..]))
            .collect();
        Particles::concat(&sources)
    }

    /// Ghosts per domain (the halo's size).
    pub fn ghost_counts(&self) -> Vec<usize> {
        self.links.iter().map(|l| l.len()).collect()
    }

    /// Copies the arrays `pick` selects from each ghost's owner into the ghost,
    /// through one buffer per receiving domain (what an MPI run would send).
    fn exchange(&mut self, pick: fn(&mut Particles) -> Vec<&mut Vec<f64>>) {
        let ranks = self.parts.len();
        for b in 0..ranks {
            let k = pick(&mut self.parts[b].p).len();
            self.buffer.clear();
            self.buffer.resize(self.links[b].len() * k, 0.0);
            for a in (0..ranks).filter(|&a| a != b) {
                let src = pick(&mut self.parts[a].p);
                for (g, &(_, owner, ia)) in self.links[b].iter().enumerate() {
                    if owner as usize == a {
                        for (c, arr) in src.iter().enumerate() {
                            self.buffer[g * k + c] = arr[ia as usize];
                        }
                    }
                }
            }
            let mut dst = pick(&mut self.parts[b].p);
            for (g, &(ig, _, _)) in self.links[b].iter().enumerate() {
                for (c, arr) in dst.iter_mut().enumerate() {
                    arr[ig as usize] = self.buffer[g * k + c];
                }
            }
            self.exchanged_values += self.buffer.len() as u64;
        }
    }

    /// The forcing's mean over every owned particle removed in each domain (ghosts'
    /// force zeroed first, so that the domains' sums hold owned particles only).
    fn balance_forcing(&mut self) {
        let mut sum = [0.0; 3];
        for (part, ghost) in self.parts.iter_mut().zip(&self.ghost) {
            zero_where(&mut part.p.force, ghost);
            let f = part.forcing.as_mut().expect("forced");
            let s = f.sum(&part.p.force);
            for c in 0..3 {
                sum[c] += s[c];
            }
        }
        let mean = sum.map(|s| s / self.n as f64);
        for (part, ghost) in self.parts.iter_mut().zip(&self.ghost) {
            subtract_mean(&mut part.p.force, mean);
            zero_where(&mut part.p.force, ghost);
        }
    }

    /// Kicks every domain by `h`; the work over owned particles.
    fn kick_all(&mut self, h: f64) -> KickWork {
        let mut w = KickWork::default();
        for part in &mut self.parts {
            let k = kick(&mut part.p, h, &mut self.kick_scratch);
            w.forcing += k.forcing;
            w.viscous += k.viscous;
        }
        w
    }

    /// Advances the run one step (the module header's seven phases).
    pub fn step(&mut self) -> Result<(), Unstable> {
        let mut e = Extremes::default();
        for (part, ghost) in self.parts.iter_mut().zip(&self.ghost) {
            e = e.join(part.extremes_where(|i| !ghost[i])?);
        }
        let (bound, lim) = self.parts[0].dt_bound_of(&e);
        let (dt, lim) = self.parts[0].choose_dt(bound, lim)?;
        let forced = self.parts[0].forcing.is_some();
        if forced {
            for part in &mut self.parts {
                let f = part.forcing.as_mut().expect("forced");
                f.draw(dt);
                f.field_located(&mut part.p.force);
            }
            self.balance_forcing();
        }
        let w1 = self.kick_all(0.5 * dt);
        self.exchange(|p| p.v.iter_mut().collect());
        let l = self.parts[0].cfg.l;
        for part in &mut self.parts {
            drift(&mut part.p, dt, l);
        }
        if self.parts.iter().any(|part| part.nl.needs_rebuild(&part.p)) {
            let whole = self.gather();
            self.split(&whole, self.ranks());
            self.resplits += 1;
        }
        self.forces();
        for part in &mut self.parts {
            part.update_alpha(dt);
        }
        if forced {
            for part in &mut self.parts {
                let f = part.forcing.as_mut().expect("forced");
                f.locate(&part.p.x);
                f.field_located(&mut part.p.force);
            }
            self.balance_forcing();
        }
        let w2 = self.kick_all(0.5 * dt);
        self.injected += w1.forcing + w2.forcing;
        self.viscous_work += w1.viscous + w2.viscous;
        self.t += dt;
        self.step += 1;
        for part in &mut self.parts {
            part.t = self.t;
            part.step = self.step;
            part.last_dt = dt;
            part.last_limiter = lim;
        }
        self.check_health()
    }

    /// The stability rules over every owned particle.
    fn check_health(&self) -> Result<(), Unstable> {
        let (mut iso, mut min_r2, mut bad) = (0, f64::INFINITY, false);
        for (part, ghost) in self.parts.iter().zip(&self.ghost) {
            let (i, m, b) = part.health_where(|k| !ghost[k]);
            iso += i;
            min_r2 = min_r2.min(m);
            bad |= b;
        }
        self.parts[0].judge_health(iso, min_r2, bad, self.n)
    }

    /// Σ m v over every owned particle.
    pub fn momentum(&self) -> [f64; 3] {
        let mut s = [0.0; 3];
        for (part, ghost) in self.parts.iter().zip(&self.ghost) {
            for (i, _) in ghost.iter().enumerate().filter(|(_, &g)| !g) {
                for (c, sc) in s.iter_mut().enumerate() {
                    *sc += part.p.mass * part.p.v[c][i];
                }
            }
        }
        s
    }
}

/// a[c][i] = 0 where `ghost[i]`.
fn zero_where(a: &mut [Vec<f64>; 3], ghost: &[bool]) {
    for comp in a.iter_mut() {
        for (x, &g) in comp.iter_mut().zip(ghost) {
            if g {
                *x = 0.0;
            }
        }
    }
}
