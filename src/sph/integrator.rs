//! Kick–drift–kick leapfrog with an adaptive time step.
//!
//! One step of length Δt: draw the forcing (A, B fixed for the whole step);
//! v += (a^p + a^v + F) Δt/2; x += v Δt (wrapped into the box); recompute ρ, a^p,
//! a^v and F at the new positions; v += (a^p + a^v + F) Δt/2. The viscous
//! acceleration of the second kick uses the half-step velocity.
//!
//! Δt = min of three bounds, written in units of Δx (the Lucy support h = 3Δx is
//! about three times the smoothing length the usual constants assume):
//! * sound: Δt ≤ C_cfl Δx / max_i (c(ρ_i) + |v_i|), c(ρ) = c_s (ρ/ρ0)^((γ−1)/2);
//! * viscous: Δt ≤ C_ν Δx² / ν;
//! * acceleration: Δt ≤ C_a √(Δx / max_i |a′_i|), a′ = a^p + a^v (the white-noise
//!   forcing, ∝ Δt^−1/2, is left out on purpose).
//!
//! Energy accounting: each kick changes the kinetic energy of particle i by exactly
//! m (v + Δv/2)·Δv; the part due to the forcing, m (v + Δv/2)·F Δt_kick, is the
//! injected work, and the part due to viscosity the explicit viscous dissipation.

use super::eos::Tait;
use super::neighbours::CHUNK;
use super::state::Particles;
use rayon::prelude::*;

/// Which bound set the step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Limiter {
    Sound,
    Viscous,
    Acceleration,
    Fixed,
}

/// Safety factors of the three bounds.
#[derive(Clone, Copy, Debug)]
pub struct DtBounds {
    pub cfl: f64,
    pub viscous: f64,
    pub acceleration: f64,
}

/// The extremes the bounds need, from one pass over the particles.
#[derive(Clone, Copy, Debug, Default)]
pub struct Extremes {
    /// max (c(ρ) + |v|)
    pub max_signal: f64,
    /// max |a^p + a^v|
    pub max_acc: f64,
    /// Some particle has a non-finite position, velocity, density or acceleration.
    pub non_finite: bool,
}

/// The extremes, with the per-chunk partials in `parts` (reused across steps).
pub fn extremes(eos: &Tait, p: &Particles, parts: &mut Vec<Extremes>) -> Extremes {
    extremes_where(eos, p, parts, |_| true)
}

/// [`extremes`] over the particles `keep` selects (a domain's owned ones).
pub fn extremes_where(
    eos: &Tait,
    p: &Particles,
    parts: &mut Vec<Extremes>,
    keep: impl Fn(usize) -> bool + Sync,
) -> Extremes {
    let n = p.n;
    let visc = p.viscous();
    parts.resize(n.div_ceil(CHUNK), Extremes::default());
    parts.par_iter_mut().enumerate().for_each(|(c, out)| {
        let mut e = Extremes::default();
        for i in (c * CHUNK..((c + 1) * CHUNK).min(n)).filter(|&i| keep(i)) {
            let v2 = p.v[0][i] * p.v[0][i] + p.v[1][i] * p.v[1][i] + p.v[2][i] * p.v[2][i];
            let mut a = [p.acc_p[0][i], p.acc_p[1][i], p.acc_p[2][i]];
            if visc {
                for (k, ak) in a.iter_mut().enumerate() {
                    *ak += p.acc_v[k][i];
                }
            }
            let a2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
            let sig = eos.sound_speed(p.rho[i]) + v2.sqrt();
            let x_ok = p.x[0][i].is_finite() && p.x[1][i].is_finite() && p.x[2][i].is_finite();
            if !(sig.is_finite() && a2.is_finite() && x_ok) {
                e.non_finite = true;
            }
            e.max_signal = e.max_signal.max(sig);
            e.max_acc = e.max_acc.max(a2.sqrt());
        }
        *out = e;
    });
    parts.iter().fold(Extremes::default(), |a, &b| a.join(b))
}

/// The adaptive step from the three bounds, and which one set it.
impl Extremes {
    /// The extremes of two sets of particles together.
    pub fn join(self, o: Extremes) -> Extremes {
        Extremes {
            max_signal: self.max_signal.max(o.max_signal),
            max_acc: self.max_acc.max(o.max_acc),
            non_finite: self.non_finite || o.non_finite,
        }
    }
}

pub fn adaptive_dt(b: &DtBounds, dx: f64, nu: Option<f64>, e: &Extremes) -> (f64, Limiter) {
    let mut dt = b.cfl * dx / e.max_signal;
    let mut lim = Limiter::Sound;
    if let Some(nu) = nu {
        if nu > 0.0 {
            let dv = b.viscous * dx * dx / nu;
            if dv < dt {
                dt = dv;
                lim = Limiter::Viscous;
            }
        }
    }
    if e.max_acc > 0.0 {
        let da = b.acceleration * (dx / e.max_acc).sqrt();
        if da < dt {
            dt = da;
            lim = Limiter::Acceleration;
        }
    }
    (dt, lim)
}

/// Work done during one kick, summed over particles (not per unit mass).
#[derive(Clone, Copy, Debug, Default)]
pub struct KickWork {
    pub forcing: f64,
    pub viscous: f64,
}

/// v += (a^p + a^v + F) h, returning the work of the forcing and of viscosity; the
/// per-chunk partial sums go to `parts` (reused across steps).
pub fn kick(p: &mut Particles, h: f64, parts: &mut Vec<KickWork>) -> KickWork {
    let m = p.mass;
    let visc = p.viscous();
    let forced = p.forced();
    let [vx, vy, vz] = &mut p.v;
    let (ap, av, f) = (&p.acc_p, &p.acc_v, &p.force);
    parts.resize(p.n.div_ceil(CHUNK), KickWork::default());
    vx.par_chunks_mut(CHUNK)
        .zip(vy.par_chunks_mut(CHUNK))
        .zip(vz.par_chunks_mut(CHUNK))
        .zip(parts.par_iter_mut())
        .enumerate()
        .for_each(|(c, (((vx, vy), vz), out))| {
            let lo = c * CHUNK;
            let mut w = KickWork::default();
            let vs: [&mut [f64]; 3] = [vx, vy, vz];
            for local in 0..vs[0].len() {
                let i = lo + local;
                let mut wf = 0.0;
                let mut wv = 0.0;
                for k in 0..3 {
                    let av_k = if visc { av[k][i] } else { 0.0 };
                    let f_k = if forced { f[k][i] } else { 0.0 };
                    let dv = (ap[k][i] + av_k + f_k) * h;
                    let vmid = vs[k][local] + 0.5 * dv;
                    if forced {
                        wf += vmid * f_k;
                    }
                    if visc {
                        wv += vmid * av_k;
                    }
                    vs[k][local] += dv;
                }
                w.forcing += m * h * wf;
                w.viscous += m * h * wv;
            }
            *out = w;
        });
    parts.iter().fold(KickWork::default(), |a, b| KickWork {
        forcing: a.forcing + b.forcing,
        viscous: a.viscous + b.viscous,
    })
}

/// x += v Δt, wrapped into [0, L); the list positions x_list += v Δt, unwrapped.
pub fn drift(p: &mut Particles, dt: f64, l: f64) {
    let v = &p.v;
    for (c, (xs, us)) in p.x.iter_mut().zip(p.x_list.iter_mut()).enumerate() {
        xs.par_chunks_mut(CHUNK)
            .zip(us.par_chunks_mut(CHUNK))
            .zip(v[c].par_chunks(CHUNK))
            .for_each(|((xs, us), vs)| {
                for ((xi, ui), &vi) in xs.iter_mut().zip(us.iter_mut()).zip(vs) {
                    *ui += vi * dt;
                    let mut q = *xi + vi * dt;
                    if !(0.0..l).contains(&q) {
                        q -= l * (q / l).floor();
                        if q >= l {
                            q -= l;
                        }
                    }
                    *xi = q;
                }
            });
    }
}
