//! `trajectory.csv`: one row per 1 ms step, the reference every multi-process run is compared to.

use shared_types::{ActuatorCommand, VehicleState};
use std::io::{self, Write};

/// The CSV header (SI units, radians).
pub const CSV_HEADER: &str = "t,x,y,z,phi,theta,psi,x_ref,y_ref,z_ref,psi_ref,u1,u2,u3,u4";
/// The CSV header of a fleet's file: each row starts with its vehicle's index.
pub const FLEET_CSV_HEADER: &str =
    "vehicle,t,x,y,z,phi,theta,psi,x_ref,y_ref,z_ref,psi_ref,u1,u2,u3,u4";

/// The header of a run of `vehicles` vehicles (a one-vehicle file has no vehicle column).
pub fn csv_header(vehicles: u32) -> &'static str {
    if vehicles > 1 {
        FLEET_CSV_HEADER
    } else {
        CSV_HEADER
    }
}

/// One row: the state of tick k, the reference it was controlled to and the command applied over
/// [t_k, t_k+1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Row {
    pub t: f64,
    pub position: [f64; 3],
    pub euler: [f64; 3],
    /// (x_ref, y_ref, z_ref, psi_ref).
    pub reference: [f64; 4],
    pub u: [f64; 4],
}

impl Row {
    /// Row for state k and the command applied after it (its echoed reference included).
    pub fn new(state: &VehicleState, applied: &ActuatorCommand) -> Self {
        Self {
            t: state.header.sim_time_ns as f64 * 1e-9,
            position: state.position,
            euler: state.euler,
            reference: applied.reference,
            u: applied.u,
        }
    }

    /// Writes the row; f64 Display is the shortest text that parses back to the same bits, so
    /// two runs' files are equal byte for byte exactly when their numbers are.
    pub fn write_csv<W: Write>(&self, w: &mut W) -> io::Result<()> {
        self.write_csv_row(None, w)
    }

    /// Writes the row, with its vehicle's index first in a fleet's file.
    pub fn write_csv_row<W: Write>(&self, vehicle: Option<u32>, w: &mut W) -> io::Result<()> {
        if let Some(i) = vehicle {
            write!(w, "{i},")?;
        }
        let [x, y, z] = self.position;
        let [phi, theta, psi] = self.euler;
        let [xr, yr, zr, psr] = self.reference;
        let [u1, u2, u3, u4] = self.u;
        writeln!(
            w,
            "{},{x},{y},{z},{phi},{theta},{psi},{xr},{yr},{zr},{psr},{u1},{u2},{u3},{u4}",
            self.t
        )
    }
}
