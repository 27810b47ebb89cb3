//! Summation density, paper eq 6: ρ_i = Σ_j m_j W(r_ij), self term included; with
//! an α switch of the artificial viscosity, the velocity gradients it reads too.
//!
//! The same pass records, per particle, the nearest of the partners it owns (the
//! minimum over all particles is the nearest pair), which the health check reads
//! after every step. Each pair is evaluated once by its owner (`pairs.rs`), which
//! adds m W to both particles; the candidates come in fixed-width blocks
//! (`block.rs`), and the self term m W(0) is added once per particle. The
//! neighbour counts the diagnostics print are counted on demand
//! (`neighbour_counts.rs`), not here.
//!
//! **Velocity gradients** ([`Gradients`]): the SPH estimates
//! ∇·v_i = −(1/ρ_i) Σ_j m_j v_ij·∇_i W_ij and ∇×v_i = −(1/ρ_i) Σ_j m_j v_ij × ∇_i W_ij
//! (∇_i W_ij = (W′/r) r_ij) are symmetric pair sums, added to both particles like
//! m W. They are summed here, where the pair loop holds few running sums, rather
//! than beside the force pass's seven: measured 5% faster for a whole Cullen–Dehnen
//! run on an AVX2 host (docs/performance.md). The velocities do not change between
//! the two passes of a step, so the values are the same; the Lucy kernel's W and
//! W′/r share q and 1 − q. After the pass `div_v` holds ∇·v_i (when summed)
//! and `curl2` |∇×v_i|² (when summed; the particle's own ρ_i, complete once every
//! pair is in). The switches read ∇·v from the change of ρ over the step instead
//! (`artificial_viscosity/morris_monaghan1997.rs`), so a step sums at most the curl;
//! the summed ∇·v is the reference the tests compare that estimate with.
//!
//! The pass is generic over the block type: eight f64 lanes straight on the
//! particle arrays (default), or sixteen f32 lanes on f32 copies of the list
//! positions (`particles.precision = "mixed"`, `simd32.rs`), whose ρ is widened
//! back to f64 for the EOS. The gradients are summed in f64 only (the artificial
//! viscosity refuses mixed precision).

use super::block::{for_each_block, Periodic};
use super::kernel::Kernel;
use super::neighbours::NeighbourList;
use super::pairs::for_each_owner;
use super::par::{disjoint3, for_each_chunk, DisjointMut};
use super::simd::{F64x8, Lanes};
use super::simd32::F32x16;
use super::state::{narrow, widen, Particles};

/// The velocity gradients summed beside ρ: what the artificial viscosity's α switch
/// reads (Cullen–Dehnen: |∇×v|² for its limiter). Both switches read ∇·v from the
/// change of ρ over the step instead; the summed `Divergence` is left to the tests
/// that compare the two estimates, and to benchmarks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gradients {
    None,
    Divergence,
    Curl,
}

impl Gradients {
    /// The pass's `G` flags: bit 0 ∇·v, bit 1 ∇×v.
    const fn flags(self) -> u8 {
        match self {
            Gradients::None => 0,
            Gradients::Divergence => DIV,
            Gradients::Curl => CURL,
        }
    }
}

/// `G` flag: Σ m (W′/r) v_ij·r_ij is summed.
const DIV: u8 = 1;
/// `G` flag: Σ m (W′/r) r_ij × v_ij is summed.
const CURL: u8 = 2;

/// Fills `p.rho` and `p.min_r2` from the half neighbour list, in the precision the
/// list's block width selects.
pub fn summation_density<K: Kernel>(k: K, nl: &NeighbourList, p: &mut Particles) {
    summation_density_with(k, nl, p, Gradients::None)
}

/// `summation_density`, and with `g` the velocity gradients: with the divergence
/// `p.div_v` ← ∇·v_i, with the curl `p.curl` ← Σ_j m (W′/r) r_ij × v_ij and
/// `p.curl2` ← |∇×v_i|². The gradients need f64 lists and the arrays allocated
/// (`Particles::enable_av`).
pub fn summation_density_with<K: Kernel>(
    k: K,
    nl: &NeighbourList,
    p: &mut Particles,
    g: Gradients,
) {
    let n = p.n;
    if nl.width() == F64x8::N {
        let (grads, div, curl) = (
            g != Gradients::None,
            g == Gradients::Divergence,
            g == Gradients::Curl,
        );
        assert!(!div || p.av_gradients(), "∇·v summed without its array");
        assert!(!curl || p.av_curl(), "∇×v summed without its arrays");
        {
            // Outputs zeroed (the pass adds into them), in one loop.
            let rho = DisjointMut::new(&mut p.rho);
            let dv = DisjointMut::new(&mut p.div_v);
            let cu = disjoint3(&mut p.curl);
            // SAFETY: each chunk writes its own indices.
            for_each_chunk(n, |r| unsafe {
                rho.slice_mut(r.clone()).fill(0.0);
                if div {
                    dv.slice_mut(r.clone()).fill(0.0);
                }
                if curl {
                    for c in &cu {
                        c.slice_mut(r.clone()).fill(0.0);
                    }
                }
            });
        }
        let x = [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]];
        let out = Out {
            rho: &mut p.rho,
            min_r2: &mut p.min_r2,
            v: [&p.v[0][..], &p.v[1][..], &p.v[2][..]],
            div: &mut p.div_v,
            curl: p.curl.each_mut().map(|a| &mut a[..]),
        };
        match g {
            Gradients::None => dispatch::<K, F64x8, 0>(k, nl, p.mass, x, out),
            Gradients::Divergence => {
                dispatch::<K, F64x8, { Gradients::Divergence.flags() }>(k, nl, p.mass, x, out)
            }
            Gradients::Curl => {
                dispatch::<K, F64x8, { Gradients::Curl.flags() }>(k, nl, p.mass, x, out)
            }
        }
        if grads {
            finish_gradients(p, div, curl);
        }
    } else {
        assert!(
            g == Gradients::None,
            "velocity gradients are summed on f64 lists only"
        );
        let w = &mut p.mirror;
        w.size_for_density(n);
        {
            // One loop: the list positions rounded to f32, the output zeroed.
            let xo = disjoint3(&mut w.x);
            let rho = DisjointMut::new(&mut w.rho);
            let xl = &p.x_list;
            // SAFETY: each chunk writes its own indices.
            for_each_chunk(n, |r| unsafe {
                for c in 0..3 {
                    narrow(xo[c].slice_mut(r.clone()), &xl[c][r.clone()]);
                }
                rho.slice_mut(r).fill(0.0);
            });
        }
        let x = [&w.x[0][..], &w.x[1][..], &w.x[2][..]];
        let out = Out {
            rho: &mut w.rho,
            min_r2: &mut p.min_r2,
            v: [&[], &[], &[]],
            div: &mut [],
            curl: [&mut [], &mut [], &mut []],
        };
        dispatch::<K, F32x16, 0>(k, nl, p.mass, x, out);
        // ρ widened to f64.
        let rho = DisjointMut::new(&mut p.rho);
        let r32 = &w.rho;
        // SAFETY: each chunk writes its own indices.
        for_each_chunk(n, |r| unsafe { widen(rho.slice_mut(r.clone()), &r32[r]) });
    }
}

/// ∇·v_i = −(1/ρ_i) Σ_j m (W′/r) v_ij·r_ij (with `div`) and |∇×v_i|² (with
/// `curl`) from the pass's sums, in one loop over the particles.
fn finish_gradients(p: &mut Particles, div: bool, curl: bool) {
    let n = p.n;
    let (rho, curl_sum) = (&p.rho, &p.curl);
    // The unchecked writes below rely on these lengths.
    assert!(!div || p.div_v.len() == n);
    assert!(!curl || p.curl2.len() == n);
    let d_out = DisjointMut::new(&mut p.div_v);
    let w2 = DisjointMut::new(&mut p.curl2);
    // SAFETY: each chunk writes its own indices, within the lengths asserted.
    for_each_chunk(n, |r| unsafe {
        let d = if div {
            d_out.slice_mut(r.clone())
        } else {
            &mut []
        };
        let w2 = if curl {
            w2.slice_mut(r.clone())
        } else {
            &mut []
        };
        for (k, i) in r.enumerate() {
            let inv = 1.0 / rho[i];
            if div {
                d[k] *= -inv;
            }
            if curl {
                let w = [curl_sum[0][i], curl_sum[1][i], curl_sum[2][i]];
                w2[k] = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * inv * inv;
            }
        }
    });
}

/// Picks the pass for the list's images: per-pair minimum image where its blocks may
/// mix them (`NeighbourList::mixed_images`).
fn dispatch<K: Kernel, V: Lanes, const G: u8>(
    k: K,
    nl: &NeighbourList,
    mass: f64,
    x: [&[V::Elem]; 3],
    out: Out<'_, V::Elem>,
) {
    if nl.mixed_images() {
        density_pass::<K, V, true, G>(k, nl, mass, x, out)
    } else {
        density_pass::<K, V, false, G>(k, nl, mass, x, out)
    }
}

/// The squared distance beyond which a pair adds exactly nothing to any pass: h²
/// widened by 1e-5, so that every lane with r² ≥ it has q = r/h ≥ 1 after the
/// roundings of √ and of the product with 1/h, in f64 and in f32 (relative errors
/// ≤ 1.2e-7), where the kernels clamp q to 1 and W, W′ vanish exactly. A block whose
/// lanes all lie beyond it is skipped (one compare and a branch): the half list
/// holds the cells' candidates within h + skin, and at Ma = 10 about 40% of its
/// blocks have no partner within h (32³, skin 0.3Δx). Skipping them leaves every
/// sum bit for bit as it was (zeros are not added).
pub fn skip_cut2(h: f64) -> f64 {
    h * h * (1.0 + 1e-5)
}

/// The pass's inputs beyond the positions and its outputs, in the block type's
/// element (`v`, `div` and `curl` empty unless the gradients are summed).
struct Out<'a, E> {
    rho: &'a mut [E],
    min_r2: &'a mut [f64],
    v: [&'a [E]; 3],
    div: &'a mut [E],
    curl: [&'a mut [E]; 3],
}

/// `G`: 0 ρ only; flags [`DIV`] Σ m (W′/r) v_ij·r_ij, [`CURL`] Σ m (W′/r) r_ij × v_ij.
fn density_pass<K: Kernel, V: Lanes, const MIXED: bool, const G: u8>(
    k: K,
    nl: &NeighbourList,
    mass: f64,
    x: [&[V::Elem]; 3],
    out: Out<'_, V::Elem>,
) {
    let splat = V::splat;
    let self_term = mass * k.w(0.0);
    // m W as one kernel: no multiplication by m per block.
    let k = k.scaled(mass);
    let n = x[0].len();
    // The outputs come zeroed (`summation_density_with`, fused with its other
    // per-particle preparation).
    let Out {
        rho,
        min_r2,
        v,
        div,
        curl,
    } = out;
    assert!(rho.len() == n && min_r2.len() == n);
    // The unchecked loads and writes below rely on these lengths.
    if G != 0 {
        assert!(v.iter().all(|c| c.len() == n));
    }
    if G & DIV != 0 {
        assert!(div.len() == n);
    }
    if G & CURL != 0 {
        assert!(curl.iter().all(|c| c.len() == n));
    }
    let rho = DisjointMut::new(rho);
    let minr2 = DisjointMut::new(min_r2);
    let div_out = DisjointMut::new(div);
    let [cx, cy, cz] = curl;
    let curl_out = [
        DisjointMut::new(cx),
        DisjointMut::new(cy),
        DisjointMut::new(cz),
    ];
    let zero = V::zero();
    let cut2 = V::splat(skip_cut2(k.h()));
    let geo = Periodic::new(nl.l);
    let to64 = V::to_f64;
    for_each_owner(nl, |i, blocks| {
        // Local copies: the kernel's parameters (m folded in) and zero then stay in
        // registers through the block loop (the compiler cannot tell that the j-side
        // stores leave the captured values alone, and would reload them per block).
        let (kern, zero, cut2) = (k, zero, cut2);
        let xi = [to64(x[0][i]), to64(x[1][i]), to64(x[2][i])];
        let vi = if G != 0 {
            [0, 1, 2].map(|c| splat(to64(v[c][i])))
        } else {
            [zero; 3]
        };
        // The owner's sums in as few registers as the build allows (`Lanes::Acc`).
        let mut acc = V::acc_zero();
        let mut rmin2 = splat(f64::INFINITY);
        let mut dv = V::acc_zero();
        let mut cu = [V::acc_zero(); 3];
        for_each_block::<V, MIXED>(xi, blocks, x, n, &geo, |rij, r2, s, valid| {
            rmin2 = rmin2.min_where(valid, r2);
            // A block with no partner inside h adds exactly zero (`skip_cut2`).
            if V::none(r2.lt(cut2) & valid) {
                return;
            }
            // W(r ≥ h) = W′(r ≥ h) = 0 exactly: no branch per lane.
            let r = r2.sqrt();
            let mw = V::select(valid, kern.w_at(r), zero);
            acc = mw.acc_add(acc);
            // SAFETY: the partners in `blocks` are this task's (pairs.rs).
            unsafe {
                mw.add_into(&rho, s, valid);
            }
            if G != 0 {
                // f = m W′/r; the sums f (v_ij·r_ij) and f (r_ij × v_ij) are the same
                // for i and j.
                let f = V::select(valid, kern.dw_dr_over_r_at(r), zero);
                // SAFETY: the block's lanes are in 0..n (block.rs), lengths
                // asserted above.
                let vij = [0, 1, 2].map(|c| vi[c] - unsafe { V::load_masked(v[c], s, valid) });
                if G & DIV != 0 {
                    let dot = rij[2].mul_add(vij[2], rij[1].mul_add(vij[1], rij[0] * vij[0]));
                    dv = f.acc_mul_add(dot, dv);
                    // SAFETY: the partners in `blocks` are this task's (pairs.rs).
                    unsafe { f.add_product_into(dot, &div_out, s, valid) };
                }
                if G & CURL != 0 {
                    let cr = [
                        rij[2].mul_add(vij[1], -(rij[1] * vij[2])),
                        rij[0].mul_add(vij[2], -(rij[2] * vij[0])),
                        rij[1].mul_add(vij[0], -(rij[0] * vij[1])),
                    ];
                    // SAFETY: as above.
                    unsafe {
                        for c in 0..3 {
                            cu[c] = f.acc_mul_add(cr[c], cu[c]);
                            f.add_product_into(cr[c], &curl_out[c], s, valid);
                        }
                    }
                }
            }
        });
        // SAFETY: particle i is this task's (pairs.rs).
        unsafe {
            rho.add(i, V::elem(self_term + V::acc_sum(acc)));
            minr2.set(i, rmin2.min_lane());
            if G & DIV != 0 {
                div_out.add(i, V::elem(V::acc_sum(dv)));
            }
            if G & CURL != 0 {
                for c in 0..3 {
                    curl_out[c].add(i, V::elem(V::acc_sum(cu[c])));
                }
            }
        }
    });
}
