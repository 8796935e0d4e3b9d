//! `trajectory.csv`: one row per 1 ms step, the reference every multi-process run is compared to.

use crate::{ActuatorCommand, VehicleState};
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

    /// Writes the row; each number is the shortest text that parses back to the same bits
    /// (zmij's Schubfach, with an exponent outside 1e-5..1e16: `5.5e-6`, `1.0`), so two runs'
    /// files are equal byte for byte exactly when their numbers are. About five times as fast
    /// as `Display` (docs/FLEET.md): a 100-vehicle fleet writes 100 000 rows a second.
    pub fn write_csv<W: Write>(&self, w: &mut W) -> io::Result<()> {
        self.write_csv_row(None, w)
    }

    /// Writes the row, with its vehicle's index first in a fleet's file.
    pub fn write_csv_row<W: Write>(&self, vehicle: Option<u32>, w: &mut W) -> io::Result<()> {
        if let Some(i) = vehicle {
            w.write_all(itoa::Buffer::new().format(i).as_bytes())?;
            w.write_all(b",")?;
        }
        let mut text = zmij::Buffer::new();
        w.write_all(text.format(self.t).as_bytes())?;
        let numbers = self
            .position
            .iter()
            .chain(&self.euler)
            .chain(&self.reference)
            .chain(&self.u);
        for &x in numbers {
            w.write_all(b",")?;
            w.write_all(text.format(x).as_bytes())?;
        }
        w.write_all(b"\n")
    }
}
