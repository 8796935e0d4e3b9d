//! A fleet's trajectory as a columnar file: `trajectory.parquet` (Apache Parquet), the rows of
//! `trajectory.csv` (vehicle, t, x, y, z, phi, theta, psi, x_ref, y_ref, z_ref, psi_ref, u1..u4),
//! one column each, which pandas, polars and pyarrow read directly. The numbers are the same
//! bits as the CSV's (doubles, no rounding): `pyarrow.parquet.read_table` gives back exactly
//! what the run computed.
//!
//! Rows are buffered per column and written as one row group per block of rows
//! ([`ROWS_PER_GROUP`]), each column byte-stream-split and zstd-compressed; a killed writer
//! leaves no footer, so the file is unreadable: a run's summary names that loss (the rows of
//! the plant's report against the file's).

use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::data_type::{DoubleType, Int32Type};
use parquet::file::properties::{WriterProperties, WriterVersion};
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::{ColumnPath, Type};
use shared_types::trajectory::{
    CsvTrajectory, Row, TrajectoryFormat, TrajectorySink, FLEET_CSV_HEADER,
};
use std::fs::File;
use std::io::{self, Write};
use std::path::Path;
use std::sync::Arc;

/// The file of a fleet's trajectory in a run's folder.
pub const FILE_NAME: &str = "trajectory.parquet";

/// Rows per row group: 128 ticks of a 1000-vehicle fleet (about 16 MB of columns in memory).
pub const ROWS_PER_GROUP: usize = 128 * 1024;

/// The double columns after `vehicle`, in the CSV's order.
fn double_columns() -> impl Iterator<Item = &'static str> {
    FLEET_CSV_HEADER.split(',').skip(1)
}

/// Errors of the Parquet trajectory.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    #[error("Parquet: {0}")]
    Parquet(#[from] parquet::errors::ParquetError),
    #[error("{0}")]
    Io(#[from] io::Error),
    #[error("{path}: column {column} is not {expected}")]
    Layout {
        path: String,
        column: usize,
        expected: &'static str,
    },
}

impl From<TrajectoryError> for io::Error {
    fn from(e: TrajectoryError) -> Self {
        match e {
            TrajectoryError::Io(e) => e,
            other => io::Error::other(other),
        }
    }
}

fn schema() -> Result<Arc<Type>, TrajectoryError> {
    use parquet::basic::{LogicalType, Repetition, Type as Physical};
    let mut fields = vec![Arc::new(
        Type::primitive_type_builder("vehicle", Physical::INT32)
            .with_repetition(Repetition::REQUIRED)
            .with_logical_type(Some(LogicalType::Integer(parquet::basic::IntType {
                bit_width: 32,
                is_signed: false,
            })))
            .build()?,
    )];
    for name in double_columns() {
        fields.push(Arc::new(
            Type::primitive_type_builder(name, Physical::DOUBLE)
                .with_repetition(Repetition::REQUIRED)
                .build()?,
        ));
    }
    Ok(Arc::new(
        Type::group_type_builder("trajectory")
            .with_fields(fields)
            .build()?,
    ))
}

/// Writes a fleet's rows into a Parquet file.
pub struct ParquetTrajectory<W: Write + Send> {
    writer: Option<SerializedFileWriter<W>>,
    vehicle: Vec<i32>,
    /// Column-major: `columns[c]` holds column c + 1 of the buffered rows.
    columns: Vec<Vec<f64>>,
    rows: u64,
}

impl ParquetTrajectory<File> {
    /// Creates `path`.
    pub fn create(path: &Path) -> Result<Self, TrajectoryError> {
        Self::new(File::create(path)?)
    }
}

impl<W: Write + Send> ParquetTrajectory<W> {
    pub fn new(out: W) -> Result<Self, TrajectoryError> {
        let mut props = WriterProperties::builder()
            .set_writer_version(WriterVersion::PARQUET_2_0)
            .set_created_by("quadsim".to_string())
            .set_dictionary_enabled(false)
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3)?))
            .set_max_row_group_row_count(Some(ROWS_PER_GROUP));
        for name in double_columns() {
            props = props.set_column_encoding(ColumnPath::from(name), Encoding::BYTE_STREAM_SPLIT);
        }
        let writer = SerializedFileWriter::new(out, schema()?, Arc::new(props.build()))?;
        let n = double_columns().count();
        Ok(Self {
            writer: Some(writer),
            vehicle: Vec::with_capacity(ROWS_PER_GROUP),
            columns: (0..n).map(|_| Vec::with_capacity(ROWS_PER_GROUP)).collect(),
            rows: 0,
        })
    }

    /// Buffers one row; a full block is written as a row group.
    pub fn push(&mut self, vehicle: u32, row: &Row) -> Result<(), TrajectoryError> {
        self.vehicle.push(vehicle as i32);
        let values = std::iter::once(row.t)
            .chain(row.position)
            .chain(row.euler)
            .chain(row.reference)
            .chain(row.u);
        for (c, v) in self.columns.iter_mut().zip(values) {
            c.push(v);
        }
        self.rows += 1;
        if self.vehicle.len() >= ROWS_PER_GROUP {
            self.flush_group()?;
        }
        Ok(())
    }

    fn flush_group(&mut self) -> Result<(), TrajectoryError> {
        if self.vehicle.is_empty() {
            return Ok(());
        }
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let mut group = writer.next_row_group()?;
        let mut c = 0;
        while let Some(mut col) = group.next_column()? {
            if c == 0 {
                col.typed::<Int32Type>()
                    .write_batch(&self.vehicle, None, None)?;
            } else {
                col.typed::<DoubleType>()
                    .write_batch(&self.columns[c - 1], None, None)?;
            }
            col.close()?;
            c += 1;
        }
        group.close()?;
        self.vehicle.clear();
        for col in &mut self.columns {
            col.clear();
        }
        Ok(())
    }

    /// Rows pushed so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Writes the last row group and the footer.
    pub fn finish(&mut self) -> Result<u64, TrajectoryError> {
        self.flush_group()?;
        if let Some(w) = self.writer.take() {
            w.close()?;
        }
        Ok(self.rows)
    }
}

impl<W: Write + Send> TrajectorySink for ParquetTrajectory<W> {
    fn row(&mut self, vehicle: u32, row: &Row) -> io::Result<()> {
        Ok(self.push(vehicle, row)?)
    }

    fn finish(&mut self) -> io::Result<()> {
        ParquetTrajectory::finish(self)?;
        Ok(())
    }
}

/// Creates the trajectory file `path` in `format` for a run of `vehicles` vehicles.
pub fn create(
    format: TrajectoryFormat,
    path: &Path,
    vehicles: u32,
) -> Result<Box<dyn TrajectorySink + Send>, TrajectoryError> {
    Ok(match format {
        TrajectoryFormat::Csv => {
            let file = io::BufWriter::with_capacity(64 * 1024, File::create(path)?);
            Box::new(CsvTrajectory::new(file, vehicles)?)
        }
        TrajectoryFormat::Parquet => Box::new(ParquetTrajectory::create(path)?),
    })
}

/// The rows of a Parquet trajectory that the footer counts (a file without footer: an error).
pub fn count_rows(path: &Path) -> Result<u64, TrajectoryError> {
    let reader = SerializedFileReader::new(File::open(path)?)?;
    Ok(reader.metadata().file_metadata().num_rows().max(0) as u64)
}

/// Reads a Parquet trajectory back: (vehicle, row) in file order.
pub fn read(path: &Path) -> Result<Vec<(u32, Row)>, TrajectoryError> {
    use parquet::column::reader::ColumnReader;
    let reader = SerializedFileReader::new(File::open(path)?)?;
    let mut out = Vec::new();
    let layout = |column| TrajectoryError::Layout {
        path: path.display().to_string(),
        column,
        expected: if column == 0 { "int32" } else { "double" },
    };
    for g in 0..reader.num_row_groups() {
        let group = reader.get_row_group(g)?;
        let n = group.metadata().num_rows().max(0) as usize;
        let mut vehicles = vec![0i32; n];
        let mut columns = vec![vec![0f64; n]; double_columns().count()];
        for c in 0..group.num_columns() {
            match (c, group.get_column_reader(c)?) {
                (0, ColumnReader::Int32ColumnReader(mut r)) => {
                    let mut values = Vec::with_capacity(n);
                    r.read_records(n, None, None, &mut values)?;
                    vehicles[..values.len()].copy_from_slice(&values);
                }
                (c, ColumnReader::DoubleColumnReader(mut r)) if c > 0 => {
                    let mut values = Vec::with_capacity(n);
                    r.read_records(n, None, None, &mut values)?;
                    columns[c - 1][..values.len()].copy_from_slice(&values);
                }
                (c, _) => return Err(layout(c)),
            }
        }
        for i in 0..n {
            let v = |c: usize| columns[c][i];
            out.push((
                vehicles[i] as u32,
                Row {
                    t: v(0),
                    position: [v(1), v(2), v(3)],
                    euler: [v(4), v(5), v(6)],
                    reference: [v(7), v(8), v(9), v(10)],
                    u: [v(11), v(12), v(13), v(14)],
                },
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(i: u32, k: u32) -> Row {
        let x = f64::from(i) * 0.1 + f64::from(k) * 1e-3;
        Row {
            t: f64::from(k) * 1e-3,
            position: [x, -x, x.sin()],
            euler: [1e-9 * x, 0.5, -0.25],
            reference: [x.cos(), 2.0, 3.0, f64::MIN_POSITIVE],
            u: [9.81, 1e-300, -0.0, x.exp()],
        }
    }

    #[test]
    fn rows_come_back_bit_for_bit_across_row_groups() {
        let dir = std::env::temp_dir().join(format!("quadsim-parquet-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(FILE_NAME);
        let mut w = ParquetTrajectory::create(&path).unwrap();
        let (vehicles, ticks) = (7u32, (ROWS_PER_GROUP as u32 / 7) + 3);
        for k in 0..ticks {
            for i in 0..vehicles {
                w.push(i, &row(i, k)).unwrap();
            }
        }
        assert_eq!(w.finish().unwrap(), u64::from(vehicles * ticks));
        assert_eq!(count_rows(&path).unwrap(), u64::from(vehicles * ticks));
        let back = read(&path).unwrap();
        assert_eq!(back.len(), (vehicles * ticks) as usize);
        for (n, (v, r)) in back.iter().enumerate() {
            let (k, i) = (n as u32 / vehicles, n as u32 % vehicles);
            assert_eq!(*v, i);
            let want = row(i, k);
            let bits = |r: &Row| {
                std::iter::once(r.t)
                    .chain(r.position)
                    .chain(r.euler)
                    .chain(r.reference)
                    .chain(r.u)
                    .map(f64::to_bits)
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(r), bits(&want), "row {n}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_file_without_footer_is_an_error_not_zero_rows() {
        let dir = std::env::temp_dir().join(format!("quadsim-parquet-torn-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(FILE_NAME);
        let mut w = ParquetTrajectory::create(&path).unwrap();
        for k in 0..10 {
            w.push(0, &row(0, k)).unwrap();
        }
        w.flush_group().unwrap();
        drop(w);
        assert!(count_rows(&path).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
