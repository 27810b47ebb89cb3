//! What the paired benchmarks share (`engine -- av_paired`, `stages -- paired`): the
//! summary of a set of block-pair ratios.

/// The median and the quartiles of `ratios` (each (slower block − base block) / base
/// block of one pair), in percent: [lower quartile, median, upper quartile], each the
/// sorted sample nearest its rank.
pub fn quartiles_percent(mut ratios: Vec<f64>) -> [f64; 3] {
    assert!(!ratios.is_empty(), "no block pairs were timed");
    ratios.sort_by(f64::total_cmp);
    let q = |f: f64| 100.0 * ratios[((ratios.len() - 1) as f64 * f).round() as usize];
    [q(0.25), q(0.5), q(0.75)]
}
