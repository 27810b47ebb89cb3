//! The reproduce runner on its tiny tier: the report names every figure, carries the
//! paper's reference numbers, and a second invocation reuses the completed runs.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

mod common;

#[test]
fn tiny_tier_report_names_every_figure_and_the_papers_numbers() {
    let dir = common::Scratch::unmade("reproduce");
    let stop = Arc::new(AtomicBool::new(false));
    let mut ids = Vec::new();
    let md_path = sphturb::analysis::reproduce::run(
        sphturb::analysis::reproduce::Tier::Tiny,
        &dir,
        2,
        false,
        &stop,
        |id| ids.push(id.to_string()),
    )
    .unwrap();
    // 13 runs of the paper's method, 12 with the artificial viscosity (4 beside the
    // method table's pairs, 8 beside the viscosity, Mach and EOS sweeps).
    assert_eq!(ids.len(), 25, "{ids:?}");
    let md = std::fs::read_to_string(&md_path).unwrap();
    for fig in [
        "Fig. 2", "Fig. 3", "Fig. 4", "Fig. 5a", "Fig. 5b", "Fig. 6", "Fig. 7", "Fig. 8",
    ] {
        assert!(md.contains(fig), "report lacks {fig}");
    }
    // The paper's reference numbers, beside ours.
    for paper in [
        "−1.9", "0.14", "0.833", "0.838", "47.3", "49.3", "< 1%", "< 5%",
    ] {
        assert!(md.contains(paper), "report lacks the paper's {paper}");
    }
    assert!(md.contains("Sensitivity to the EOS"));
    // The method column: each pair of runs, both methods.
    assert!(md.contains("## The method"));
    for id in [
        "ma10",
        "ma10-av",
        "ma10-hi",
        "ma10-av-hi",
        "ma1-av",
        "ma3-av",
    ] {
        assert!(
            md.contains(&format!("| `{id}` | ")),
            "method table lacks {id}"
        );
    }
    assert!(md.contains("| `ma3-gamma1-d0` | 1 | 0 |"));
    // The AV method's rows beside the paper's in the sweeps' tables.
    assert!(md.contains("| `ma3-gamma1-d0-av` | 1 | 0 |"));
    assert!(md.contains("| `ma10-nu2e-3-av` | 2e-3 |"));
    assert!(md.contains("| `ma0.1-av` | 0.1 |"));
    assert!(md.contains("b(γ = 1) / b(γ = 7)"));
    for f in [
        "fig2_spectrum.svg",
        "fig3_density_pdf.svg",
        "fig5a_flatness_re.svg",
        "fig5b_flatness_ma.svg",
        "fig7_acceleration_pdfs.svg",
        "fig8_zeta4.svg",
    ] {
        assert!(dir.join(f).exists(), "{f}");
        assert!(md.contains(&format!("]({f})")), "{f} not shown");
    }
    // Every run is a complete run directory with its own report.
    for id in &ids {
        assert!(
            dir.join("runs").join(id).join("report/report.md").exists(),
            "{id}"
        );
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("reproduce.json")).unwrap())
            .unwrap();
    assert!(
        json["failures"].as_array().unwrap().is_empty(),
        "{}",
        json["failures"]
    );
    // A second invocation reuses the completed runs: the same report.
    let t = std::time::Instant::now();
    sphturb::analysis::reproduce::run(
        sphturb::analysis::reproduce::Tier::Tiny,
        &dir,
        2,
        false,
        &stop,
        |_| {},
    )
    .unwrap();
    assert_eq!(md, std::fs::read_to_string(&md_path).unwrap());
    assert!(t.elapsed().as_secs_f64() < 5.0);
}
