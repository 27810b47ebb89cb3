//! The members' scatter of an ensemble's headline measures (docs/ensembles.md).
//!
//! A merged report pools every member's frames; its batch-means errors see the
//! fluctuations *within* a window. Slow fluctuations — the forced E_k swinging over
//! a few T_D, the rare shock events that carry the acceleration flatness — change from
//! one realisation to the next but barely within one window, so the batch errors
//! understate a window statistic's uncertainty (the E_k drift's SE is 0.42 of the true
//! scatter over a window of 4 correlation times, `stationarity`). Independent members
//! measure it directly: for each headline x (a stage's [`Stage::headlines`], JSON
//! pointers into its report) the block holds every member's own value x_r (its share
//! reported alone, exactly that member's report), their mean x̄ = Σ x_r / K, the sample
//! standard deviation s = (Σ (x_r − x̄)² / (K − 1))^½ and the mean's standard error
//! s/√K, the smallest and the largest value, beside the merged report's value
//! (pooled: a ratio of sums such as the flatness ⟨a⁴⟩/⟨a²⟩² is not the mean of the
//! members' ratios; null where the runs were compared side by side, `sphturb merge
//! --scatter`).
//!
//! A member whose report has no value (null, not a number) is left out of the
//! mean and counted in `missing`; with fewer than two values s and its error are null.
//!
//! [`Stage::headlines`]: crate::pipeline::Stage::headlines

use serde_json::{json, Value};

/// Mean, sample standard deviation and standard error of the mean of `values`
/// (None: too few for them — no value for the mean, fewer than two for the others).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scatter {
    pub mean: Option<f64>,
    pub sd: Option<f64>,
    pub se: Option<f64>,
}

/// The [`Scatter`] of the values present in `values`.
pub fn scatter(values: &[Option<f64>]) -> Scatter {
    let xs: Vec<f64> = values.iter().flatten().copied().collect();
    let k = xs.len() as f64;
    if xs.is_empty() {
        return Scatter {
            mean: None,
            sd: None,
            se: None,
        };
    }
    let mean = xs.iter().sum::<f64>() / k;
    if xs.len() < 2 {
        return Scatter {
            mean: Some(mean),
            sd: None,
            se: None,
        };
    }
    let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (k - 1.0)).sqrt();
    Scatter {
        mean: Some(mean),
        sd: Some(sd),
        se: Some(sd / k.sqrt()),
    }
}

/// The number at `pointer` in `report`, if there is one.
fn number_at(report: &Value, pointer: &str) -> Option<f64> {
    report.pointer(pointer).and_then(Value::as_f64)
}

/// The `member_scatter` block of a merged report: for each headline pointer, the
/// members' values (in member order), their mean, sd and the mean's error, and the
/// merged report's own value there.
pub fn member_scatter(headlines: &[&str], merged: &Value, members: &[Value]) -> Value {
    let mut measures = serde_json::Map::new();
    for &p in headlines {
        let values: Vec<Option<f64>> = members.iter().map(|m| number_at(m, p)).collect();
        let s = scatter(&values);
        let present = || values.iter().flatten().copied();
        measures.insert(
            p.trim_start_matches('/').replace('/', "."),
            json!({
                "pointer": p,
                "members": values,
                "missing": values.iter().filter(|v| v.is_none()).count(),
                "mean": s.mean,
                "sd": s.sd,
                "se": s.se,
                "min": present().reduce(f64::min),
                "max": present().reduce(f64::max),
                "merged": number_at(merged, p),
            }),
        );
    }
    json!({
        "members": members.len(),
        "measures": measures,
        "definition": "per headline: each member's own value (its share reported alone), their mean, sample sd and se = sd/√K (independent realisations: it includes the slow fluctuations a window's batch errors miss), min and max, and the merged (pooled) report's value (null when the runs are compared side by side)",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scatter_is_the_sample_mean_sd_and_its_error_over_the_present_values() {
        let s = scatter(&[Some(1.0), None, Some(2.0), Some(3.0), Some(6.0)]);
        // mean 3, squares 4 + 1 + 0 + 9 = 14 over K − 1 = 3.
        assert_eq!(s.mean, Some(3.0));
        let sd = (14.0f64 / 3.0).sqrt();
        assert!((s.sd.unwrap() - sd).abs() < 1e-15);
        assert!((s.se.unwrap() - sd / 2.0).abs() < 1e-15);
        let one = scatter(&[None, Some(4.0)]);
        assert_eq!((one.mean, one.sd, one.se), (Some(4.0), None, None));
        assert_eq!(scatter(&[None]).mean, None);
    }

    #[test]
    fn member_scatter_reads_each_pointer_and_counts_the_missing() {
        let members = [
            json!({"a": {"b": 1.0}, "c": 5.0}),
            json!({"a": {"b": 3.0}, "c": null}),
        ];
        let merged = json!({"a": {"b": 2.5}, "c": 5.0});
        let block = member_scatter(&["/a/b", "/c"], &merged, &members);
        let ab = &block["measures"]["a.b"];
        assert_eq!(ab["members"], json!([1.0, 3.0]));
        assert_eq!(ab["mean"], 2.0);
        assert_eq!(ab["se"], 1.0);
        assert_eq!(ab["merged"], 2.5);
        assert_eq!(
            (ab["min"].as_f64(), ab["max"].as_f64()),
            (Some(1.0), Some(3.0))
        );
        let c = &block["measures"]["c"];
        assert_eq!(c["missing"], 1);
        assert_eq!(c["mean"], 5.0);
        assert_eq!(c["sd"], Value::Null);
        assert_eq!(
            (c["min"].as_f64(), c["max"].as_f64()),
            (Some(5.0), Some(5.0))
        );
    }
}
