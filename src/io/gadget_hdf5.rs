//! HDF5 snapshots in the Gadget/SWIFT layout (V. Springel, MNRAS 364, 1105, 2005, the
//! Gadget-2 HDF5 format; SWIFT, Schaller et al. 2024, keeps the same names), the files
//! that yt, swiftsimio-like readers and h5py scripts of the SPH community read.
//!
//! One file per snapshot, every particle gas (`PartType0`), rows in permanent-id order:
//!
//! | dataset (`/PartType0/…`) | shape, type | quantity |
//! |---|---|---|
//! | `Coordinates` | (N, 3) f64 | x ∈ [0, L)³ |
//! | `Velocities` | (N, 3) f64 | v |
//! | `Masses` | (N,) f64 | m = ρ0 L³/N (all equal) |
//! | `Density` | (N,) f64 | summation density ρ_i, paper eq 6 |
//! | `Pressure` | (N,) f64 | Tait p(ρ_i), eq 5, with the c_s in force |
//! | `InternalEnergy` | (N,) f64 | u(ρ_i) = ∫_{ρ0}^{ρ_i} p/ρ′² dρ′ (barotropic; `sph/eos.rs`) |
//! | `SmoothingLength` | (N,) f64 | the kernel's full support h (W = 0 for r ≥ h) |
//! | `ParticleIDs` | (N,) u64 | permanent id (= row) |
//! | `Acceleration` | (N, 3) f64 | a′ = a^p + a^v (eqs 8, 9), without the forcing |
//! | `ForcingAcceleration` | (N, 3) f64 | Kida–Orszag force per mass, eq 10 (forced runs only) |
//! | `ViscousAcceleration` | (N, 3) f64 | a^v alone (viscous runs): leapfrog state a restart reads |
//!
//! `/Header` carries the Gadget attributes, with *scalar* `BoxSize`, `Time`,
//! `NumFilesPerSnapshot` (yt 4.4 opens a Gadget file only so), `NumPart_ThisFile`,
//! `NumPart_Total`, `NumPart_Total_HighWord` (u32 × 6), `MassTable` (f64 × 6, the gas
//! entry the uniform mass), `Redshift = 0`, cosmology off (`Omega0 = OmegaLambda = 0`,
//! `HubbleParam = 1`), `Flag_DoublePrecision = 1`, `Dimension = 3`; sphturb's own `Step`,
//! `TimeStep` Δt, `SoundSpeed` c_s, `ReferenceDensity` ρ0, `KernelSupport` h and
//! `KinematicViscosity` ν (0: inviscid) beside them. `/Units` states that every quantity is in the code's
//! units (L = 2π, ρ0 = 1; c_s sets the velocity scale): the cgs conversion factors are
//! 1 and the attributes say so. Every dataset has `Description` and `Units` attributes.
//!
//! The reader half (`read_vec3`) is what initial conditions from a file use
//! (`scene/initial_file.rs`): it checks the dataset exists, has shape (N, 3) and a
//! floating-point type, and leaves the physical checks to the scene.

use hdf5_pure::{AttrValue, Datatype, File, FileBuilder};
use std::path::Path;

/// sphturb's own dataset: the viscous acceleration of the state (see
/// `scene::initial_file::InitialState::viscous_acc`).
pub const VISCOUS_ACCELERATION: &str = "PartType0/ViscousAcceleration";

/// The data of one snapshot, every per-particle array in permanent-id order.
pub struct Snapshot<'a> {
    pub step: u64,
    pub t: f64,
    pub dt: f64,
    pub box_size: f64,
    pub mass: f64,
    pub rho0: f64,
    pub cs: f64,
    pub h: f64,
    /// Kinematic viscosity ν of the run (None: inviscid).
    pub nu: Option<f64>,
    /// (N, 3) row-major.
    pub x: &'a [f64],
    pub v: &'a [f64],
    pub a: &'a [f64],
    /// a^v alone (viscous runs), what a restart needs besides x and v.
    pub a_viscous: Option<&'a [f64]>,
    pub force: Option<&'a [f64]>,
    pub rho: &'a [f64],
    pub pressure: &'a [f64],
    pub internal_energy: &'a [f64],
}

fn described(units: &str, text: &str) -> [(&'static str, AttrValue); 2] {
    [
        ("Description", AttrValue::VarLenString(text.into())),
        ("Units", AttrValue::VarLenString(units.into())),
    ]
}

/// Writes `s` as an HDF5 file at `path` (replacing it).
pub fn write(path: &Path, s: &Snapshot) -> Result<(), String> {
    let n = s.rho.len();
    let mut b = FileBuilder::new();
    let mut header = b.create_group("Header");
    let counts = vec![n as u32, 0, 0, 0, 0, 0];
    let high = vec![(n as u64 >> 32) as u32, 0, 0, 0, 0, 0];
    for (k, v) in [
        ("NumPart_ThisFile", AttrValue::U32Array(counts.clone())),
        ("NumPart_Total", AttrValue::U32Array(counts)),
        ("NumPart_Total_HighWord", AttrValue::U32Array(high)),
        (
            "MassTable",
            AttrValue::F64Array(vec![s.mass, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ),
        ("Time", AttrValue::F64(s.t)),
        ("Redshift", AttrValue::F64(0.0)),
        ("BoxSize", AttrValue::F64(s.box_size)),
        ("NumFilesPerSnapshot", AttrValue::I32(1)),
        ("Omega0", AttrValue::F64(0.0)),
        ("OmegaLambda", AttrValue::F64(0.0)),
        ("HubbleParam", AttrValue::F64(1.0)),
        ("Flag_Sfr", AttrValue::I32(0)),
        ("Flag_Cooling", AttrValue::I32(0)),
        ("Flag_Feedback", AttrValue::I32(0)),
        ("Flag_StellarAge", AttrValue::I32(0)),
        ("Flag_Metals", AttrValue::I32(0)),
        ("Flag_DoublePrecision", AttrValue::I32(1)),
        ("Dimension", AttrValue::I32(3)),
        ("Step", AttrValue::U64(s.step)),
        ("TimeStep", AttrValue::F64(s.dt)),
        ("SoundSpeed", AttrValue::F64(s.cs)),
        ("ReferenceDensity", AttrValue::F64(s.rho0)),
        ("KernelSupport", AttrValue::F64(s.h)),
        ("KinematicViscosity", AttrValue::F64(s.nu.unwrap_or(0.0))),
        (
            "Generator",
            AttrValue::String(format!("sphturb {}", env!("CARGO_PKG_VERSION"))),
        ),
    ] {
        header.set_attr(k, v);
    }
    b.add_group(header.finish());

    let mut units = b.create_group("Units");
    for k in [
        "Unit length in cgs (U_L)",
        "Unit mass in cgs (U_M)",
        "Unit time in cgs (U_t)",
        "Unit current in cgs (U_I)",
        "Unit temperature in cgs (U_T)",
    ] {
        units.set_attr(k, AttrValue::F64(1.0));
    }
    units.set_attr(
        "Description",
        AttrValue::String(
            "dimensionless code units: box side L = 2π, reference density ρ0 = 1, \
             velocities in the units of the scene's c_s; the cgs factors are 1 by convention"
                .into(),
        ),
    );
    b.add_group(units.finish());

    let mut g = b.create_group("PartType0");
    // One f64 dataset of shape (N, 3) or (N,) with its two attributes.
    let dataset = |g: &mut hdf5_pure::GroupBuilder, name: &str, d: &[f64], shape: &[u64], attrs| {
        let ds = g.create_dataset(name);
        ds.with_f64_data(d).with_shape(shape);
        for (k, v) in attrs {
            ds.set_attr(k, v);
        }
    };
    let (n3, n1) = ([n as u64, 3], [n as u64]);
    let vec3 = |g: &mut hdf5_pure::GroupBuilder, name: &str, d: &[f64], attrs| {
        dataset(g, name, d, &n3, attrs)
    };
    let scalar = |g: &mut hdf5_pure::GroupBuilder, name: &str, d: &[f64], attrs| {
        dataset(g, name, d, &n1, attrs)
    };
    vec3(
        &mut g,
        "Coordinates",
        s.x,
        described("L", "positions in [0, L)^3, rows in permanent-id order"),
    );
    vec3(&mut g, "Velocities", s.v, described("L/T", "velocities"));
    vec3(
        &mut g,
        "Acceleration",
        s.a,
        described(
            "L/T^2",
            "pressure + viscous acceleration a^p + a^v (paper eqs 8, 9), without the forcing",
        ),
    );
    if let Some(av) = s.a_viscous {
        vec3(
            &mut g,
            "ViscousAcceleration",
            av,
            described(
                "L/T^2",
                "viscous acceleration a^v (paper eq 9) as the next step's first kick uses it \
                 (evaluated with the half-step velocity); read back by a restart",
            ),
        );
    }
    if let Some(f) = s.force {
        vec3(
            &mut g,
            "ForcingAcceleration",
            f,
            described("L/T^2", "Kida-Orszag forcing per unit mass (paper eq 10)"),
        );
    }
    scalar(
        &mut g,
        "Masses",
        &vec![s.mass; n],
        described("M", "particle mass rho0 L^3 / N (all equal)"),
    );
    scalar(
        &mut g,
        "Density",
        s.rho,
        described("M/L^3", "summation density (paper eq 6)"),
    );
    scalar(
        &mut g,
        "Pressure",
        s.pressure,
        described("M/(L T^2)", "Tait pressure p(rho) (paper eq 5)"),
    );
    scalar(
        &mut g,
        "InternalEnergy",
        s.internal_energy,
        described(
            "L^2/T^2",
            "barotropic specific internal energy u(rho) = int_rho0^rho p/rho'^2 drho'",
        ),
    );
    scalar(
        &mut g,
        "SmoothingLength",
        &vec![s.h; n],
        described("L", "kernel full support h (W = 0 for r >= h)"),
    );
    let ids: Vec<u64> = (0..n as u64).collect();
    let ds = g.create_dataset("ParticleIDs");
    ds.with_u64_data(&ids).with_shape(&[n as u64]);
    for (k, v) in described(
        "1",
        "permanent particle id (its index on the initial state)",
    ) {
        ds.set_attr(k, v);
    }
    b.add_group(g.finish());
    b.write(path).map_err(|e| e.to_string())
}

/// Reads the (N, 3) floating-point dataset `name` (e.g. `PartType0/Coordinates`) as
/// rows; every error names the dataset and what is wrong.
pub fn read_vec3(file: &File, name: &str) -> Result<Vec<[f64; 3]>, String> {
    let ds = file
        .dataset(name)
        .map_err(|_| format!("dataset /{name} is missing"))?;
    let shape = ds
        .shape()
        .map_err(|e| format!("dataset /{name}: cannot read its shape: {e}"))?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(format!(
            "dataset /{name} has shape {shape:?}; expected (N, 3)"
        ));
    }
    match ds.datatype() {
        Ok(Datatype::FloatingPoint { .. }) => {}
        Ok(other) => {
            return Err(format!(
                "dataset /{name} has type {other:?}; expected floating point (f32 or f64)"
            ))
        }
        Err(e) => return Err(format!("dataset /{name}: cannot read its type: {e}")),
    }
    let flat = ds
        .read_f64()
        .map_err(|e| format!("dataset /{name}: cannot read its values: {e}"))?;
    Ok(flat.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect())
}

/// Opens an HDF5 file for reading.
pub fn open(path: &Path) -> Result<File, String> {
    File::open(path).map_err(|e| format!("not a readable HDF5 file: {e}"))
}

/// The numeric attribute `name` of `/Header` as numbers (one for a scalar, like
/// Gadget's `BoxSize`; three for SWIFT's), if present.
pub fn header_f64s(file: &File, name: &str) -> Option<Vec<f64>> {
    let g = file.group("Header").ok()?;
    let attrs = g.attrs().ok()?;
    let a = attrs.get(name)?;
    a.as_f64().map(|v| vec![v]).or_else(|| a.to_f64s())
}
