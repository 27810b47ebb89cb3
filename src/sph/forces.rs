//! The pair-force pass: pressure (eq 8) and, when the scene asks for it, viscosity
//! (eq 9) in one traversal of the neighbour list.
//!
//! Each pair is evaluated once, by its owner (`pairs.rs`). The pass is generic over
//! the kernel and over `VISCOUS`, so a scene without
//! viscosity compiles to a loop that never evaluates the viscous term (no
//! multiplication by zero). The pair terms themselves live in `pressure.rs` and
//! `viscosity/espanol_revenga.rs`. It is generic over the block type too: eight
//! f64 lanes on the particle arrays, or sixteen f32 lanes on f32 copies
//! (`particles.precision = "mixed"`), whose accelerations are widened back to f64.
//!
//! The artificial viscosity (`artificial_viscosity/monaghan1997.rs`), when the scene
//! has it, is a pair term along r_ij like the pressure term: its factor is folded
//! into the pressure factor, so it adds no read-modify-write of the accelerations
//! (`acc_p` then holds a^p + a^AV). The velocity gradients its α switches read are
//! summed by the density pass (`density.rs`; faster there, docs/performance.md). f64
//! lanes only (the scene refuses mixed precision with it).

use super::artificial_viscosity::{monaghan1997, AvParams};
use super::block::{for_each_block, Periodic};
use super::density::skip_cut2;
use super::eos::Tait;
use super::kernel::Kernel;
use super::neighbours::{NeighbourList, CHUNK};
use super::pairs::for_each_owner;
use super::par::{det_sum_with, disjoint3, for_each_chunk, DisjointMut};
use super::simd::{F64x8, Lanes};
use super::simd32::F32x16;
use super::state::{narrow, widen, Particles};
use super::{pressure, viscosity::espanol_revenga};
use rayon::prelude::*;

/// p/ρ² from the EOS, and 1/ρ, for every particle; with the artificial viscosity
/// also the local sound speed c(ρ_i) its signal velocity reads and q_i = α_i/(4ρ_i).
pub fn update_pressure(eos: &Tait, p: &mut Particles) {
    if p.av() {
        // One pass for both: ρ read once.
        p.p_over_rho2
            .par_chunks_mut(CHUNK)
            .zip(p.inv_rho.par_chunks_mut(CHUNK))
            .zip(
                p.sound
                    .par_chunks_mut(CHUNK)
                    .zip(p.av_q.par_chunks_mut(CHUNK)),
            )
            .zip(p.rho.par_chunks(CHUNK).zip(p.alpha.par_chunks(CHUNK)))
            .for_each(|(((pr, ir), (c, q)), (rho, alpha))| {
                // The EOS as a local copy and the slices cut to one length: the
                // compiler then keeps its constants in registers and vectorises the
                // loop (through the captured reference it reloaded and recomputed
                // them per particle: ten times slower, docs/performance.md).
                let eos = *eos;
                let n = pr.len();
                let (ir, c, q) = (&mut ir[..n], &mut c[..n], &mut q[..n]);
                let (rho, alpha) = (&rho[..n], &alpha[..n]);
                for i in 0..n {
                    let r = rho[i];
                    (ir[i], pr[i]) = inverse_and_p_over_rho2(&eos, r);
                    c[i] = eos.sound_speed(r);
                    q[i] = monaghan1997::quarter_alpha_over_rho(alpha[i], r);
                }
            });
        return;
    }
    p.p_over_rho2
        .par_chunks_mut(CHUNK)
        .zip(p.inv_rho.par_chunks_mut(CHUNK))
        .zip(p.rho.par_chunks(CHUNK))
        .for_each(|((pr, ir), rho)| {
            // As above.
            let eos = *eos;
            let n = pr.len();
            let (ir, rho) = (&mut ir[..n], &rho[..n]);
            for i in 0..n {
                (ir[i], pr[i]) = inverse_and_p_over_rho2(&eos, rho[i]);
            }
        });
}

/// 1/ρ and p/ρ² = p(ρ) (1/ρ)² (eq 5) of one particle.
#[inline(always)]
fn inverse_and_p_over_rho2(eos: &Tait, rho: f64) -> (f64, f64) {
    let inv = 1.0 / rho;
    (inv, eos.pressure(rho) * inv * inv)
}

/// `pair_forces` with the artificial viscosity `av` when it is `Some` (f64 lists
/// only); its α/ρ and sound speeds come from `update_pressure`. The return value is
/// the pair power of the artificial viscosity Σ m_i v_i·a_i^AV (≤ 0; 0 without it),
/// summed with the per-chunk partials in `partials` (reused across calls: no
/// allocation per step).
pub fn pair_forces_with<K: Kernel, const VISCOUS: bool>(
    k: K,
    eta: f64,
    av: Option<&AvParams>,
    nl: &NeighbourList,
    p: &mut Particles,
    partials: &mut Vec<[f64; 1]>,
) -> f64 {
    let Some(av) = av else {
        pair_forces::<K, VISCOUS>(k, eta, nl, p);
        return 0.0;
    };
    assert!(
        nl.width() == F64x8::N && p.av(),
        "the artificial viscosity runs on f64 lists with its arrays allocated"
    );
    let n = p.n;
    {
        let ap = disjoint3(&mut p.acc_p);
        let avv = disjoint3(&mut p.acc_v);
        let pw = DisjointMut::new(&mut p.av_power);
        // SAFETY: each chunk writes its own indices.
        for_each_chunk(n, |r| unsafe {
            pw.slice_mut(r.clone()).fill(0.0);
            for c in 0..3 {
                ap[c].slice_mut(r.clone()).fill(0.0);
                if VISCOUS {
                    avv[c].slice_mut(r.clone()).fill(0.0);
                }
            }
        });
    }
    let c = Consts {
        mass: p.mass,
        visc_c: 5.0 / 3.0 * eta,
    };
    let io = Io {
        x: [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]],
        v: [&p.v[0][..], &p.v[1][..], &p.v[2][..]],
        pr: &p.p_over_rho2,
        inv_rho: &p.inv_rho,
        acc_p: p.acc_p.each_mut().map(|a| &mut a[..]),
        acc_v: p.acc_v.each_mut().map(|a| &mut a[..]),
    };
    let aio = AvIo {
        beta: av.beta,
        sound: &p.sound,
        av_q: &p.av_q,
        power: &mut p.av_power,
    };
    if nl.mixed_images() {
        force_pass::<K, F64x8, VISCOUS, true, true>(k, c, nl, io, aio)
    } else {
        force_pass::<K, F64x8, VISCOUS, false, true>(k, c, nl, io, aio)
    }
    let pw = &p.av_power;
    p.mass * det_sum_with(n, partials, |i| [pw[i]])[0]
}

/// Fills `p.acc_p` (and `p.acc_v` when `VISCOUS`), with η the dynamic viscosity,
/// in the precision the list's block width selects. Each pair is evaluated once,
/// by its owner (`pairs.rs`), and its antisymmetric terms are added to i and
/// subtracted from j: momentum is conserved pair by pair.
pub fn pair_forces<K: Kernel, const VISCOUS: bool>(
    k: K,
    eta: f64,
    nl: &NeighbourList,
    p: &mut Particles,
) {
    let n = p.n;
    assert!((0..3).all(|c| p.acc_p[c].len() == n && (!VISCOUS || p.acc_v[c].len() == n)));
    let c = Consts {
        mass: p.mass,
        visc_c: 5.0 / 3.0 * eta,
    };
    if nl.width() == F64x8::N {
        {
            // Outputs zeroed (the pass adds into them), in one loop.
            let ap = disjoint3(&mut p.acc_p);
            let av = disjoint3(&mut p.acc_v);
            // SAFETY: each chunk writes its own indices.
            for_each_chunk(n, |r| unsafe {
                for c in 0..3 {
                    ap[c].slice_mut(r.clone()).fill(0.0);
                    if VISCOUS {
                        av[c].slice_mut(r.clone()).fill(0.0);
                    }
                }
            });
        }
        let io = Io {
            x: [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]],
            v: [&p.v[0][..], &p.v[1][..], &p.v[2][..]],
            pr: &p.p_over_rho2,
            inv_rho: &p.inv_rho,
            acc_p: p.acc_p.each_mut().map(|a| &mut a[..]),
            acc_v: p.acc_v.each_mut().map(|a| &mut a[..]),
        };
        dispatch::<K, F64x8, VISCOUS>(k, c, nl, io);
    } else {
        let w = &mut p.mirror;
        w.size_for_forces(n, VISCOUS);
        {
            // One loop: the inputs rounded to f32, the outputs zeroed.
            let xo = disjoint3(&mut w.x);
            let vo = disjoint3(&mut w.v);
            let ap = disjoint3(&mut w.acc_p);
            let av = disjoint3(&mut w.acc_v);
            let pr = DisjointMut::new(&mut w.p_over_rho2);
            let ir = DisjointMut::new(&mut w.inv_rho);
            let (xl, v, pr64, ir64) = (&p.x_list, &p.v, &p.p_over_rho2, &p.inv_rho);
            // SAFETY: each chunk writes its own indices (all sized n above).
            for_each_chunk(n, |r| unsafe {
                for c in 0..3 {
                    narrow(xo[c].slice_mut(r.clone()), &xl[c][r.clone()]);
                    ap[c].slice_mut(r.clone()).fill(0.0);
                    if VISCOUS {
                        narrow(vo[c].slice_mut(r.clone()), &v[c][r.clone()]);
                        av[c].slice_mut(r.clone()).fill(0.0);
                    }
                }
                narrow(pr.slice_mut(r.clone()), &pr64[r.clone()]);
                if VISCOUS {
                    narrow(ir.slice_mut(r.clone()), &ir64[r]);
                }
            });
        }
        let io = Io {
            x: [&w.x[0][..], &w.x[1][..], &w.x[2][..]],
            v: [&w.v[0][..], &w.v[1][..], &w.v[2][..]],
            pr: &w.p_over_rho2,
            inv_rho: &w.inv_rho,
            acc_p: w.acc_p.each_mut().map(|a| &mut a[..]),
            acc_v: w.acc_v.each_mut().map(|a| &mut a[..]),
        };
        dispatch::<K, F32x16, VISCOUS>(k, c, nl, io);
        // One loop: the accelerations widened back to f64.
        let ap = disjoint3(&mut p.acc_p);
        let av = disjoint3(&mut p.acc_v);
        let (ap32, av32) = (&w.acc_p, &w.acc_v);
        // SAFETY: each chunk writes its own indices.
        for_each_chunk(n, |r| unsafe {
            for c in 0..3 {
                widen(ap[c].slice_mut(r.clone()), &ap32[c][r.clone()]);
                if VISCOUS {
                    widen(av[c].slice_mut(r.clone()), &av32[c][r.clone()]);
                }
            }
        });
    }
}

#[derive(Clone, Copy)]
struct Consts {
    mass: f64,
    /// (5/3) η, the viscous prefactor of eq 9 (its m_j is folded into the kernel).
    visc_c: f64,
}

/// The pass's inputs and outputs, in the block type's element.
struct Io<'a, E> {
    x: [&'a [E]; 3],
    v: [&'a [E]; 3],
    pr: &'a [E],
    inv_rho: &'a [E],
    acc_p: [&'a mut [E]; 3],
    acc_v: [&'a mut [E]; 3],
}

/// The artificial viscosity's inputs and outputs (f64 only; empty when off).
struct AvIo<'a, E> {
    beta: f64,
    sound: &'a [E],
    /// q = α/(4ρ) per particle.
    av_q: &'a [E],
    /// Per owner: Σ s_ij v_ij·r_ij.
    power: &'a mut [E],
}

impl<E> AvIo<'static, E> {
    fn none() -> AvIo<'static, E> {
        AvIo {
            beta: 0.0,
            sound: &[],
            av_q: &[],
            power: &mut [],
        }
    }
}

fn dispatch<K: Kernel, V: Lanes, const VISCOUS: bool>(
    k: K,
    c: Consts,
    nl: &NeighbourList,
    io: Io<'_, V::Elem>,
) {
    if nl.mixed_images() {
        force_pass::<K, V, VISCOUS, true, false>(k, c, nl, io, AvIo::none())
    } else {
        force_pass::<K, V, VISCOUS, false, false>(k, c, nl, io, AvIo::none())
    }
}

/// `AV`: with the artificial viscosity (per-particle α; the element type is then f64).
fn force_pass<K: Kernel, V: Lanes, const VISCOUS: bool, const MIXED: bool, const AV: bool>(
    k: K,
    consts: Consts,
    nl: &NeighbourList,
    io: Io<'_, V::Elem>,
    aio: AvIo<'_, V::Elem>,
) {
    let splat = V::splat;
    // m W′/r as one kernel (all masses equal): the mass of eqs 8 and 9 costs no
    // multiplication per block.
    let k = k.scaled(consts.mass);
    let Io {
        x,
        v,
        pr,
        inv_rho,
        acc_p,
        acc_v,
    } = io;
    let n = x[0].len();
    // The unchecked block loads below rely on these lengths (block.rs).
    assert!(pr.len() == n && acc_p.iter().all(|a| a.len() == n));
    if VISCOUS {
        assert!(v.iter().all(|c| c.len() == n) && inv_rho.len() == n);
        assert!(acc_v.iter().all(|a| a.len() == n));
    }
    // The outputs come zeroed (`pair_forces`, fused with its other per-particle
    // preparation).
    let [apx, apy, apz] = acc_p;
    let [avx, avy, avz] = acc_v;
    let ap_out = [
        DisjointMut::new(apx),
        DisjointMut::new(apy),
        DisjointMut::new(apz),
    ];
    let av_out = [
        DisjointMut::new(avx),
        DisjointMut::new(avy),
        DisjointMut::new(avz),
    ];
    let AvIo {
        beta,
        sound,
        av_q,
        power,
    } = aio;
    if AV {
        // The unchecked loads and writes below rely on these lengths.
        assert!(v.iter().all(|c| c.len() == n));
        assert!(sound.len() == n && av_q.len() == n && power.len() == n);
    }
    let av_beta = V::splat(beta);
    let power_out = DisjointMut::new(power);
    let geo = Periodic::new(nl.l);
    let to64 = V::to_f64;
    let cut2 = V::splat(skip_cut2(k.h()));
    for_each_owner(nl, |i, blocks| {
        // Local copies, kept in registers through the block loop (see density.rs).
        let (kern, cut2) = (k, cut2);
        let xi = [to64(x[0][i]), to64(x[1][i]), to64(x[2][i])];
        let pri = splat(to64(pr[i]));
        let vi = if VISCOUS || AV {
            [0, 1, 2].map(|c| splat(to64(v[c][i])))
        } else {
            [V::zero(); 3]
        };
        let ci_v = if VISCOUS {
            splat(consts.visc_c * to64(inv_rho[i]))
        } else {
            V::zero()
        };
        let (c_i, q_i) = if AV {
            (splat(to64(sound[i])), splat(to64(av_q[i])))
        } else {
            (V::zero(), V::zero())
        };
        // Per-lane partial sums of i: a = minus the pressure (and artificial
        // viscous) term, b = viscous; pw the AV pair power.
        // In as few registers as the build allows (`Lanes::Acc`).
        let mut a = [V::acc_zero(); 3];
        let mut b = [V::acc_zero(); 3];
        let mut pw = V::acc_zero();
        for_each_block::<V, MIXED>(xi, blocks, x, n, &geo, |rij, r2, s, valid| {
            // A block with no partner inside h adds exactly zero (`skip_cut2`).
            if V::none(r2.lt(cut2) & valid) {
                return;
            }
            // W′(r ≥ h) = 0 exactly, so candidates beyond h add nothing; lanes
            // past the end of the block are zero.
            let r = r2.sqrt();
            let f = V::select(valid, kern.dw_dr_over_r_at(r), V::zero());
            // f = m W′/r.
            // SAFETY (loads): the block's lanes are in 0..n (block.rs), lengths
            // asserted above.
            let prj = unsafe { V::load_masked(pr, s, valid) };
            // The pair term is −sp r_ij (`pressure::factor`): sp r_ij summed for i
            // (subtracted once below) and added to j (antisymmetric), by fused
            // multiply–adds.
            #[allow(unused_mut)]
            let mut sp = pressure::factor(pri, prj, f);
            // SAFETY: as for p/ρ² above.
            let vij = if VISCOUS || AV {
                [0, 1, 2].map(|c| vi[c] - unsafe { V::load_masked(v[c], s, valid) })
            } else {
                [V::zero(); 3]
            };
            // v_ij·r_ij, read by the artificial and the physical viscosity, and
            // the viscous term's projection dot/r², whose division the artificial
            // viscosity's approach speed shares (w = min(proj, 0) r).
            let (dot, proj) = if VISCOUS || AV {
                let dot = rij[2].mul_add(vij[2], rij[1].mul_add(vij[1], rij[0] * vij[0]));
                let proj = if VISCOUS {
                    espanol_revenga::projection(dot, r2)
                } else {
                    V::zero()
                };
                (dot, proj)
            } else {
                (V::zero(), V::zero())
            };
            if AV {
                // SAFETY: as for p/ρ² above.
                let (cj, qj) = unsafe {
                    (
                        V::load_masked(sound, s, valid),
                        V::load_masked(av_q, s, valid),
                    )
                };
                let w = if VISCOUS {
                    proj.min(V::zero()) * r
                } else {
                    monaghan1997::approach(dot, r)
                };
                let sa = monaghan1997::factor_from_w(f, w, av_beta, c_i, cj, q_i, qj);
                // a_i = −sp r_ij + sa r_ij: one factor for both terms.
                sp = sp - sa;
                pw = sa.acc_mul_add(dot, pw);
            }
            for c in 0..3 {
                a[c] = sp.acc_mul_add(rij[c], a[c]);
            }
            // SAFETY: the partners in `blocks` are this task's (pairs.rs).
            unsafe {
                for c in 0..3 {
                    sp.add_product_into(rij[c], &ap_out[c], s, valid);
                }
            }
            if VISCOUS {
                let coef = ci_v * unsafe { V::load_masked(inv_rho, s, valid) };
                let av = espanol_revenga::pair_with_projection(coef, f, rij, vij, proj);
                for c in 0..3 {
                    b[c] = av[c].acc_add(b[c]);
                }
                // SAFETY: as above.
                unsafe {
                    for c in 0..3 {
                        av[c].sub_into(&av_out[c], s, valid);
                    }
                }
            }
        });
        // SAFETY: particle i is this task's (pairs.rs).
        unsafe {
            for c in 0..3 {
                ap_out[c].add(i, V::elem(-V::acc_sum(a[c])));
                if VISCOUS {
                    av_out[c].add(i, V::elem(V::acc_sum(b[c])));
                }
            }
            if AV {
                // Owned by i alone: a plain write.
                power_out.set(i, V::elem(V::acc_sum(pw)));
            }
        }
    });
}
