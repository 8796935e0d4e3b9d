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

/// Where a run's rows go, one call per vehicle and tick: `trajectory.csv` ([`CsvTrajectory`])
/// or a fleet's `trajectory.parquet` (the `flightlog` crate's).
pub trait TrajectorySink {
    /// Vehicle `vehicle`'s row of a tick (a fleet's rows of a tick come in vehicle order).
    fn row(&mut self, vehicle: u32, row: &Row) -> io::Result<()>;
    /// Writes what is buffered (and a file's footer).
    fn finish(&mut self) -> io::Result<()>;
}

/// `trajectory.csv`: the header, then a row per line (with its vehicle first in a fleet's).
pub struct CsvTrajectory<W: Write> {
    out: W,
    fleet: bool,
    /// One row's text: handed to `out` in one piece, so that a write(2) ends on a row.
    line: Vec<u8>,
}

impl<W: Write> CsvTrajectory<W> {
    /// Writes the header of a run of `vehicles` vehicles.
    pub fn new(mut out: W, vehicles: u32) -> io::Result<Self> {
        writeln!(out, "{}", csv_header(vehicles))?;
        Ok(Self {
            out,
            fleet: vehicles > 1,
            line: Vec::with_capacity(512),
        })
    }
}

impl<W: Write> TrajectorySink for CsvTrajectory<W> {
    fn row(&mut self, vehicle: u32, row: &Row) -> io::Result<()> {
        self.line.clear();
        row.write_csv_row(self.fleet.then_some(vehicle), &mut self.line)?;
        self.out.write_all(&self.line)
    }

    fn finish(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

/// The format of a run's trajectory file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrajectoryFormat {
    /// `trajectory.csv`: text, the default for one vehicle.
    Csv,
    /// `trajectory.parquet`: columnar, the default for a fleet (a 1000-vehicle fleet's CSV is
    /// gigabytes of text, and formatting it sets the pace of a lockstep run).
    Parquet,
}

impl TrajectoryFormat {
    /// The default for a run of `vehicles` vehicles.
    pub fn default_for(vehicles: u32) -> Self {
        if vehicles > 1 {
            TrajectoryFormat::Parquet
        } else {
            TrajectoryFormat::Csv
        }
    }

    /// The file's name in the run's folder.
    pub fn file_name(self) -> &'static str {
        match self {
            TrajectoryFormat::Csv => "trajectory.csv",
            TrajectoryFormat::Parquet => "trajectory.parquet",
        }
    }

    /// Its name on the command line: `csv` or `parquet`.
    pub fn as_str(self) -> &'static str {
        match self {
            TrajectoryFormat::Csv => "csv",
            TrajectoryFormat::Parquet => "parquet",
        }
    }

    /// Parses `csv` or `parquet`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "csv" => Ok(TrajectoryFormat::Csv),
            "parquet" => Ok(TrajectoryFormat::Parquet),
            _ => Err(format!("'{s}' is not a trajectory format (csv or parquet)")),
        }
    }
}
