//! `sphturb stream --from DIR`: recorded .npy frames go through the same stages.
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::pipeline::Stage;
use sphturb::stats::structure::StructureFunctions;
use std::io::Write;
use std::path::Path;

/// Writes a C-order little-endian .npy (format 1.0), as numpy.save does.
fn write_npy(path: &Path, shape: &[usize], data: &[f64], f32s: bool) {
    let descr = if f32s { "<f4" } else { "<f8" };
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_s = if shape.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_s}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut f = std::fs::File::create(path).unwrap();
    f.write_all(b"\x93NUMPY\x01\x00").unwrap();
    f.write_all(&(header.len() as u16).to_le_bytes()).unwrap();
    f.write_all(header.as_bytes()).unwrap();
    for &x in data {
        if f32s {
            f.write_all(&(x as f32).to_le_bytes()).unwrap();
        } else {
            f.write_all(&x.to_le_bytes()).unwrap();
        }
    }
}

fn close_json(a: &serde_json::Value, b: &serde_json::Value) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() <= 1e-14 * x.abs().max(y.abs()), "{x} vs {y}");
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len());
            x.iter().zip(y).for_each(|(p, q)| close_json(p, q));
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(x.len(), y.len());
            for (k, v) in x {
                close_json(v, &y[k]);
            }
        }
        _ => assert_eq!(a, b),
    }
}

fn brownian(nt: usize, n: usize) -> Vec<[Vec<f64>; 3]> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let g = Normal::new(0.0, 0.1).unwrap();
    let mut v = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    (0..nt)
        .map(|_| {
            for c in 0..3 {
                for x in v[c].iter_mut() {
                    *x += g.sample(&mut rng);
                }
            }
            v.clone()
        })
        .collect()
}

fn interleave(frames: &[[Vec<f64>; 3]]) -> Vec<f64> {
    frames
        .iter()
        .flat_map(|f| (0..f[0].len()).flat_map(move |i| [f[0][i], f[1][i], f[2][i]]))
        .collect()
}

fn run(dir: &Path, extra: &[&str]) -> (Option<i32>, Vec<serde_json::Value>, String) {
    let mut args = vec![
        "stream",
        "--from",
        dir.to_str().unwrap(),
        "--lags",
        "1,3,9",
        "--every",
        "1000",
    ];
    args.extend_from_slice(extra);
    common::sphturb_json(&args)
}

#[test]
fn recorded_frames_give_the_same_structure_functions() {
    let dir = common::Scratch::dir("rec");
    let (nt, n) = (60, 50);
    let frames = brownian(nt, n);
    let t: Vec<f64> = (0..nt).map(|k| 0.5 * k as f64).collect();
    write_npy(&dir.join("t.npy"), &[nt], &t, false);
    write_npy(&dir.join("v.npy"), &[nt, n, 3], &interleave(&frames), false);
    let (code, lines, err) = run(&dir, &["--stages", "structure,acceleration"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("stage acceleration skipped"), "{err}");
    assert!(lines.iter().any(|l| l["record"] == "notice"));
    let fin = lines
        .iter()
        .find(|l| l["record"] == "stats" && l["final"] == true)
        .unwrap();
    // The same frames straight into the stage.
    let mut sf = StructureFunctions::new(vec![1, 3, 9], None).unwrap();
    for (k, v) in frames.iter().enumerate() {
        let f = sphturb::pipeline::Frame {
            step: k as u64,
            t: t[k],
            dt: 0.5,
            v: v.clone(),
            ..Default::default()
        };
        sf.consume(&f).unwrap();
    }
    let direct = sf.report();
    // Same numbers (to the last-digit rounding of JSON text parsing).
    close_json(&fin["report"]["lags"], &direct["lags"]);
    // float32 arrays are read too (values rounded to f32).
    write_npy(&dir.join("v.npy"), &[nt, n, 3], &interleave(&frames), true);
    let (code, lines, err) = run(&dir, &["--stages", "structure"]);
    assert_eq!(code, Some(0), "{err}");
    let fin = lines
        .iter()
        .find(|l| l["record"] == "stats" && l["final"] == true)
        .unwrap();
    let s2_32 = fin["report"]["lags"][1]["S"][1].as_f64().unwrap();
    let s2_64 = direct["lags"][1]["S"][1].as_f64().unwrap();
    assert!((s2_32 - s2_64).abs() < 1e-5 * s2_64);
    // A shape that does not match is refused with the file named.
    write_npy(
        &dir.join("rho.npy"),
        &[nt, n + 1],
        &vec![1.0; nt * (n + 1)],
        false,
    );
    let (code, _, err) = run(&dir, &["--stages", "density"]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("rho.npy") && err.contains("does not match"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Each bad recording of issue 14 is refused with exit 2 and a message naming the
/// file, the frame and the particle of the first bad value (never a silent `null`),
/// and a good recording beside it still streams.
#[test]
fn bad_recorded_frames_are_refused_with_file_frame_and_particle() {
    let dir = common::Scratch::dir("rec-bad");
    let (nt, n) = (20, 30);
    let frames = brownian(nt, n);
    let t: Vec<f64> = (0..nt).map(|k| 0.5 * k as f64).collect();
    let good_v = interleave(&frames);
    let write_good = || {
        write_npy(&dir.join("t.npy"), &[nt], &t, false);
        write_npy(&dir.join("v.npy"), &[nt, n, 3], &good_v, false);
        write_npy(&dir.join("rho.npy"), &[nt, n], &vec![1.0; nt * n], false);
    };
    write_good();
    let (code, _, err) = run(&dir, &["--stages", "structure,density"]);
    assert_eq!(code, Some(0), "the good recording streams: {err}");
    // A NaN velocity: frame 7, particle 11, component 2.
    let mut v = good_v.clone();
    v[(7 * n + 11) * 3 + 2] = f64::NAN;
    write_npy(&dir.join("v.npy"), &[nt, n, 3], &v, false);
    let (code, _, err) = run(&dir, &["--stages", "structure"]);
    assert_eq!(code, Some(2), "{err}");
    for w in ["v.npy", "frame 7", "particle 11", "component 2", "finite"] {
        assert!(err.contains(w), "NaN velocity: {w} missing in {err}");
    }
    write_good();
    // A negative density: frame 3, particle 5.
    let mut rho = vec![1.0; nt * n];
    rho[3 * n + 5] = -0.5;
    write_npy(&dir.join("rho.npy"), &[nt, n], &rho, false);
    let (code, _, err) = run(&dir, &["--stages", "density"]);
    assert_eq!(code, Some(2), "{err}");
    for w in ["rho.npy", "frame 3", "particle 5", "> 0"] {
        assert!(err.contains(w), "negative density: {w} missing in {err}");
    }
    write_good();
    // Times that do not increase; times that are not evenly spaced (structure).
    let mut t2 = t.clone();
    t2[9] = t2[8];
    write_npy(&dir.join("t.npy"), &[nt], &t2, false);
    let (code, _, err) = run(&dir, &["--stages", "density"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("t.npy") && err.contains("frame 9") && err.contains("increase"),
        "{err}"
    );
    let mut t3 = t.clone();
    t3[12] += 0.1;
    write_npy(&dir.join("t.npy"), &[nt], &t3, false);
    let (code, _, err) = run(&dir, &["--stages", "structure"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("t.npy") && err.contains("evenly spaced") && err.contains("--lags-time"),
        "{err}"
    );
    // …which lags in time accept: each bin holds pairs within τ(1 ± 0.1).
    let (code, lines, err) = common::sphturb_json(&[
        "stream",
        "--from",
        dir.to_str().unwrap(),
        "--stages",
        "structure",
        "--lags-time",
        "0.5,1.5,4.5",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let fin = lines
        .iter()
        .find(|l| l["record"] == "stats" && l["final"] == true)
        .unwrap();
    for (k, tau) in [0.5, 1.5, 4.5].into_iter().enumerate() {
        let l = &fin["report"]["lags"][k];
        let (lo, hi) = (
            l["tau_min"].as_f64().unwrap(),
            l["tau_max"].as_f64().unwrap(),
        );
        assert!(
            lo >= 0.9 * tau - 1e-12 && hi <= 1.1 * tau + 1e-12,
            "bin {k}: {lo}..{hi}"
        );
        assert!(l["S"][1].as_f64().unwrap() > 0.0);
    }
    // …which the density stage does not need.
    let (code, _, err) = run(&dir, &["--stages", "density"]);
    assert_eq!(code, Some(0), "{err}");
    // An empty recording.
    write_npy(&dir.join("t.npy"), &[0], &[], false);
    write_npy(&dir.join("v.npy"), &[0, n, 3], &[], false);
    let (code, _, err) = run(&dir, &["--stages", "density"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("empty"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
