//! `[fleet]`: N vehicles flying the same reference, each offset by its place in the layout, with
//! its own noise seeds and optional per-vehicle overrides (sweeps) of vehicle, plant or controller
//! values. [`Scenario::vehicle_specs`] expands the fleet into one one-vehicle scenario per vehicle.

use super::validate::{finite, invalid, non_negative, InvalidValue};
use super::Scenario;
use serde::{Deserialize, Serialize};

/// Most vehicles a fleet may hold.
pub const MAX_VEHICLES: u32 = 4096;

/// Sections whose values the vehicles share (a sweep may not set them), and the message saying so.
const SHARED_SECTIONS: [&str; 5] = ["fleet", "run", "planner", "faults", "launch"];
/// Keys outside those sections that are still shared: the tick is the fleet's one clock.
const SHARED_KEYS: [&str; 1] = ["plant.dt"];
const SHARED_MESSAGE: &str = "the vehicles of a fleet share one clock and one reference; \
                              sweep vehicle, plant or controller values";

/// How the vehicles' offsets from the shared reference are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// Rows of `columns` vehicles in the y-z plane, `spacing` apart (default).
    #[default]
    Grid,
    /// One offset per vehicle, listed in `points`.
    Points,
}

/// A per-vehicle override of one scenario value: `values` (one per vehicle) or the linear range
/// `from`..`to` over the fleet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Sweep {
    /// Dotted path of the value in the scenario, e.g. "controller.kx1".
    pub key: String,
    /// Exactly one TOML value per vehicle, of the type the key takes.
    pub values: Option<Vec<toml::Value>>,
    /// Value of vehicle 0 of the range: value_i = from + (to - from) i / (N - 1).
    pub from: Option<f64>,
    /// Value of vehicle N - 1 of the range.
    pub to: Option<f64>,
}

impl Sweep {
    /// The value vehicle `i` of `n` gets (fleet already validated). A range gives an integer
    /// where the key's current value is an integer and the range value is a whole number.
    fn value(&self, i: u32, n: u32, integer: bool) -> toml::Value {
        if let Some(values) = &self.values {
            return values[i as usize].clone();
        }
        let (from, to) = (self.from.unwrap_or(0.0), self.to.unwrap_or(0.0));
        let v = if n == 1 {
            from
        } else if i == n - 1 {
            to
        } else {
            from + (to - from) * f64::from(i) / f64::from(n - 1)
        };
        if integer && v.fract() == 0.0 && v.abs() < 9.0e15 {
            toml::Value::Integer(v as i64)
        } else {
            toml::Value::Float(v)
        }
    }

    /// Field naming this sweep's value for vehicle `i` in messages.
    fn field(&self, j: usize, i: u32) -> String {
        if self.values.is_some() {
            format!("fleet.sweep[{j}].values[{i}]")
        } else {
            format!("fleet.sweep[{j}] (vehicle {i})")
        }
    }
}

/// The fleet: how many vehicles, where they fly relative to the reference, their seeds, sweeps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FleetConfig {
    /// Number of vehicles N, 1..=MAX_VEHICLES.
    pub vehicles: u32,
    /// How the offsets are laid out.
    pub layout: Layout,
    /// Grid: vehicles per row.
    pub columns: u32,
    /// Grid: [dy, dz] between neighbouring columns / rows, m.
    pub spacing: [f64; 2],
    /// Points: exactly N offsets [dx, dy, dz], m.
    pub points: Vec<[f64; 3]>,
    /// Vehicle i's wind, state-noise and sensor seeds are the scenario's + i * seed_stride
    /// (wrapping).
    pub seed_stride: u64,
    /// Closest approach of two vehicles below this is warned, m.
    pub min_separation: f64,
    /// Per-vehicle overrides.
    pub sweep: Vec<Sweep>,
}

impl Default for FleetConfig {
    fn default() -> Self {
        Self {
            vehicles: 1,
            layout: Layout::Grid,
            columns: 32,
            spacing: [1.5, 1.5],
            points: Vec::new(),
            seed_stride: 1,
            min_separation: 0.5,
            sweep: Vec::new(),
        }
    }
}

/// One vehicle of the fleet: its index, its offset from the shared reference (the controller adds
/// it to the reference) and its one-vehicle scenario (start position already offset).
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    pub index: u32,
    pub offset: [f64; 3],
    pub scenario: Scenario,
}

impl FleetConfig {
    /// The layout's offsets, one per vehicle (with `points`, the points as listed).
    pub fn offsets(&self) -> Vec<[f64; 3]> {
        match self.layout {
            Layout::Points => self.points.clone(),
            Layout::Grid => {
                let columns = self.columns.max(1);
                (0..self.vehicles)
                    .map(|i| {
                        [
                            0.0,
                            f64::from(i % columns) * self.spacing[0],
                            f64::from(i / columns) * self.spacing[1],
                        ]
                    })
                    .collect()
            }
        }
    }

    /// Checks the section on its own (that the sweeps' keys and values fit the scenario is
    /// checked by [`Scenario::validate`]).
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let n = self.vehicles;
        if !(1..=MAX_VEHICLES).contains(&n) {
            return Err(invalid(
                "fleet.vehicles",
                n,
                &format!("must be in 1..={MAX_VEHICLES}"),
            ));
        }
        if self.columns == 0 {
            return Err(invalid("fleet.columns", self.columns, "must be >= 1"));
        }
        for (k, s) in self.spacing.iter().enumerate() {
            finite(&format!("fleet.spacing[{k}]"), *s)?;
        }
        match self.layout {
            Layout::Points if self.points.len() != n as usize => {
                return Err(invalid(
                    "fleet.points",
                    format!("{} offsets", self.points.len()),
                    &format!("must hold exactly {n} offsets, one per vehicle"),
                ));
            }
            Layout::Grid if !self.points.is_empty() => {
                return Err(invalid(
                    "fleet.points",
                    format!("{} offsets", self.points.len()),
                    "must be empty with layout = \"grid\" (points are used with layout = \"points\")",
                ));
            }
            _ => {}
        }
        for (i, p) in self.points.iter().enumerate() {
            for (c, v) in p.iter().enumerate() {
                finite(&format!("fleet.points[{i}][{c}]"), *v)?;
            }
        }
        non_negative("fleet.min_separation", self.min_separation)?;
        for (j, sweep) in self.sweep.iter().enumerate() {
            self.validate_sweep(j, sweep)?;
        }
        Ok(())
    }

    fn validate_sweep(&self, j: usize, sweep: &Sweep) -> Result<(), InvalidValue> {
        let key = &sweep.key;
        let key_field = format!("fleet.sweep[{j}].key");
        if key.is_empty() || key.split('.').any(|s| s.trim().is_empty()) {
            return Err(invalid(
                &key_field,
                format!("{key:?}"),
                "must be a dotted path into the scenario, e.g. \"controller.kx1\"",
            ));
        }
        let section = key.split('.').next().unwrap_or_default();
        if SHARED_SECTIONS.contains(&section) || SHARED_KEYS.contains(&key.as_str()) {
            return Err(invalid(&key_field, format!("{key:?}"), SHARED_MESSAGE));
        }
        for (k, other) in self.sweep[..j].iter().enumerate() {
            if overlaps(key, &other.key) {
                return Err(invalid(
                    &key_field,
                    format!("{key:?}"),
                    &format!(
                        "must not set a value fleet.sweep[{k}].key = {:?} sets too",
                        other.key
                    ),
                ));
            }
        }
        let n = self.vehicles as usize;
        match (&sweep.values, sweep.from, sweep.to) {
            (Some(values), None, None) => {
                if values.len() != n {
                    return Err(invalid(
                        &format!("fleet.sweep[{j}].values"),
                        format!("{} values", values.len()),
                        &format!("must hold exactly {n} values, one per vehicle"),
                    ));
                }
            }
            (None, Some(from), Some(to)) => {
                finite(&format!("fleet.sweep[{j}].from"), from)?;
                finite(&format!("fleet.sweep[{j}].to"), to)?;
            }
            _ => {
                return Err(invalid(
                    &format!("fleet.sweep[{j}]"),
                    key,
                    "must give exactly one of `values` or `from` and `to`",
                ));
            }
        }
        Ok(())
    }
}

/// True when one dotted key is the other or a table holding it.
fn overlaps(a: &str, b: &str) -> bool {
    let within = |long: &str, short: &str| {
        long.strip_prefix(short)
            .is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
    };
    within(a, b) || within(b, a)
}

impl Scenario {
    /// The fleet expanded: vehicle i's one-vehicle scenario is this one with the sweeps' values for
    /// i set, the start position moved by the offset (components with offset 0 untouched), the
    /// wind and state-noise seeds + i * seed_stride (wrapping), and the default (one-vehicle)
    /// fleet. Every vehicle's scenario is validated; an error names the sweep or the offset.
    pub fn vehicle_specs(&self) -> Result<Vec<VehicleSpec>, InvalidValue> {
        self.fleet.validate()?;
        let one = self.one_vehicle();
        let offsets = self.fleet.offsets();
        let sweeps = &self.fleet.sweep;
        let table = if sweeps.is_empty() {
            None
        } else {
            Some(self.sweep_table(&one)?)
        };
        let mut specs = Vec::with_capacity(offsets.len());
        for (i, offset) in (0..self.fleet.vehicles).zip(offsets) {
            let scenario = match &table {
                None => Ok(self.place(one.clone(), i, &offset)),
                Some((table, integer)) => self
                    .swept(table, integer, sweeps.len(), i)
                    .map(|s| self.place(s, i, &offset)),
            };
            let scenario = match scenario {
                Ok(s) if s.validate().is_ok() => s,
                _ => return Err(self.explain(&one, table.as_ref(), i, &offset)),
            };
            specs.push(VehicleSpec {
                index: i,
                offset,
                scenario,
            });
        }
        Ok(specs)
    }

    /// Checks that the fleet expands: with sweeps, by expanding it; without, by checking every
    /// vehicle's offset start position (the only thing that differs between the vehicles).
    pub(crate) fn validate_fleet_expansion(&self) -> Result<(), InvalidValue> {
        if !self.fleet.sweep.is_empty() {
            return self.vehicle_specs().map(|_| ());
        }
        for (i, offset) in self.fleet.offsets().iter().enumerate() {
            let mut plant = self.plant.clone();
            shift(&mut plant.initial_position, offset);
            plant
                .validate()
                .map_err(|e| self.offset_error(i as u32, e))?;
        }
        Ok(())
    }

    /// This scenario with the default fleet, and no faults: fault injection acts on the fleet's
    /// samples (its `vehicles` lists name vehicles of the fleet), not on one vehicle's scenario.
    fn one_vehicle(&self) -> Scenario {
        Scenario {
            vehicle: self.vehicle.clone(),
            plant: self.plant.clone(),
            controller: self.controller.clone(),
            planner: self.planner.clone(),
            run: self.run.clone(),
            faults: super::FaultsConfig::default(),
            fleet: FleetConfig::default(),
            sensors: self.sensors.clone(),
            estimator: self.estimator.clone(),
            launch: super::LaunchConfig::default(),
            base_dir: self.base_dir.clone(),
        }
    }

    /// `one` as a TOML table, with the sweeps' keys checked against it; also, per sweep, whether
    /// the key's current value is an integer.
    fn sweep_table(&self, one: &Scenario) -> Result<(toml::Table, Vec<bool>), InvalidValue> {
        let table = match toml::Value::try_from(one) {
            Ok(toml::Value::Table(t)) => t,
            Ok(_) => unreachable!("a struct serializes to a table"),
            Err(e) => {
                return Err(invalid(
                    "fleet.sweep",
                    "the scenario",
                    &format!("cannot be swept: it cannot be written as TOML ({e})"),
                ))
            }
        };
        let mut integer = Vec::with_capacity(self.fleet.sweep.len());
        for (j, sweep) in self.fleet.sweep.iter().enumerate() {
            let (path, last) = split_key(&sweep.key);
            let mut t = &table;
            for segment in path {
                match t.get(segment) {
                    Some(toml::Value::Table(inner)) => t = inner,
                    _ => return Err(unknown_key(j, &sweep.key, "")),
                }
            }
            integer.push(matches!(t.get(last), Some(toml::Value::Integer(_))));
        }
        Ok((table, integer))
    }

    /// Vehicle i's scenario with the first `count` sweeps set (offset and seeds not yet applied).
    fn swept(
        &self,
        table: &toml::Table,
        integer: &[bool],
        count: usize,
        i: u32,
    ) -> Result<Scenario, toml::de::Error> {
        let mut t = table.clone();
        for (sweep, integer) in self.fleet.sweep[..count].iter().zip(integer) {
            set(
                &mut t,
                &sweep.key,
                sweep.value(i, self.fleet.vehicles, *integer),
            );
        }
        let mut s: Scenario = toml::Value::Table(t).try_into()?;
        s.base_dir = self.base_dir.clone();
        Ok(s)
    }

    /// Moves vehicle i to its offset and strides its seeds.
    fn place(&self, mut s: Scenario, i: u32, offset: &[f64; 3]) -> Scenario {
        shift(&mut s.plant.initial_position, offset);
        let stride = u64::from(i).wrapping_mul(self.fleet.seed_stride);
        s.plant.wind.seed = s.plant.wind.seed.wrapping_add(stride);
        s.plant.state_noise.seed = s.plant.state_noise.seed.wrapping_add(stride);
        s.sensors.seed = s.sensors.seed.wrapping_add(stride);
        s
    }

    /// Why vehicle i's scenario fails: the base scenario, its offset, or the first sweep that
    /// breaks it (sweeps are added one at a time).
    fn explain(
        &self,
        one: &Scenario,
        table: Option<&(toml::Table, Vec<bool>)>,
        i: u32,
        offset: &[f64; 3],
    ) -> InvalidValue {
        if let Err(e) = one.validate() {
            return e;
        }
        if let Err(e) = self.place(one.clone(), i, offset).validate() {
            return self.offset_error(i, e);
        }
        let n = self.fleet.vehicles;
        if let Some((table, integer)) = table {
            for (j, sweep) in self.fleet.sweep.iter().enumerate() {
                let value = sweep.value(i, n, integer[j]);
                let message = match self.swept(table, integer, j + 1, i) {
                    Err(e) => {
                        let (path, last) = split_key(&sweep.key);
                        let known = lookup(table, &path).is_some_and(|t| t.contains_key(last));
                        if !known {
                            return unknown_key(j, &sweep.key, e.message());
                        }
                        format!("{} = {value} does not fit: {}", sweep.key, e.message())
                    }
                    Ok(s) => match self.place(s, i, offset).validate() {
                        Ok(()) => continue,
                        Err(e) => e.to_string(),
                    },
                };
                return invalid(&sweep.field(j, i), value, &message);
            }
        }
        invalid(
            "fleet",
            format!("vehicle {i}"),
            "the vehicle's scenario is invalid",
        )
    }

    fn offset_error(&self, i: u32, e: InvalidValue) -> InvalidValue {
        let offset = self.fleet.offsets()[i as usize];
        let (field, value) = match self.fleet.layout {
            Layout::Grid => ("fleet.spacing".to_string(), self.fleet.spacing.to_vec()),
            Layout::Points => (format!("fleet.points[{i}]"), offset.to_vec()),
        };
        invalid(
            &field,
            format!("{value:?}"),
            &format!("vehicle {i}, offset by {offset:?}, starts invalid: {e}"),
        )
    }
}

/// Adds the non-zero components of `offset` (a zero leaves the value as it is, sign included).
fn shift(position: &mut [f64; 3], offset: &[f64; 3]) {
    for (p, o) in position.iter_mut().zip(offset) {
        if *o != 0.0 {
            *p += *o;
        }
    }
}

/// "a.b.c" as (["a", "b"], "c").
fn split_key(key: &str) -> (Vec<&str>, &str) {
    let mut path: Vec<&str> = key.split('.').collect();
    let last = path.pop().unwrap_or_default();
    (path, last)
}

fn lookup<'t>(table: &'t toml::Table, path: &[&str]) -> Option<&'t toml::Table> {
    path.iter()
        .try_fold(table, |t, segment| match t.get(*segment) {
            Some(toml::Value::Table(inner)) => Some(inner),
            _ => None,
        })
}

/// Sets the dotted `key` in `table` (its parent tables exist: checked by `sweep_table`).
fn set(table: &mut toml::Table, key: &str, value: toml::Value) {
    let (path, last) = split_key(key);
    let mut t = table;
    for segment in path {
        match t.get_mut(segment) {
            Some(toml::Value::Table(inner)) => t = inner,
            _ => return,
        }
    }
    t.insert(last.to_string(), value);
}

fn unknown_key(j: usize, key: &str, detail: &str) -> InvalidValue {
    let detail = if detail.is_empty() {
        String::new()
    } else {
        format!(" ({detail})")
    };
    invalid(
        &format!("fleet.sweep[{j}].key"),
        format!("{key:?}"),
        &format!("must name a value of the scenario: there is no such key{detail}"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigError;
    use std::path::Path;

    fn parse(text: &str) -> Result<Scenario, ConfigError> {
        Scenario::from_toml_str(text, Path::new("test.toml"))
    }

    fn invalid_field(text: &str) -> InvalidValue {
        match parse(text) {
            Err(ConfigError::Invalid { source, .. }) => source,
            other => panic!("{text}: {other:?}"),
        }
    }

    #[test]
    fn default_is_one_vehicle_at_the_reference_and_expansion_is_the_identity() {
        let s = parse("").unwrap();
        assert_eq!(s.fleet, FleetConfig::default());
        assert_eq!(s.fleet.offsets(), vec![[0.0; 3]]);
        let specs = s.vehicle_specs().unwrap();
        assert_eq!(specs.len(), 1);
        assert_eq!(specs[0].index, 0);
        assert_eq!(specs[0].offset, [0.0; 3]);
        assert_eq!(specs[0].scenario, s);
        assert_eq!(specs[0].scenario.base_dir, s.base_dir);
    }

    #[test]
    fn one_vehicle_fleet_keeps_every_value_bit_identical() {
        let mut s = Scenario::paper();
        s.plant.initial_position = [-0.0, 0.1, 0.0];
        s.plant.initial_euler = [-0.0, 1e-300, 0.1 + 0.2];
        s.fleet.layout = Layout::Points;
        s.fleet.points = vec![[0.0, -0.0, 0.0]];
        let v = s.vehicle_specs().unwrap().remove(0).scenario;
        let bits = |a: [f64; 3]| a.map(f64::to_bits);
        assert_eq!(
            bits(v.plant.initial_position),
            bits(s.plant.initial_position)
        );
        // Also through the TOML round trip of a sweep.
        s.fleet.sweep = vec![Sweep {
            key: "controller.kx1".into(),
            from: Some(7.0),
            to: Some(8.0),
            ..Sweep::default()
        }];
        let v = s.vehicle_specs().unwrap().remove(0).scenario;
        assert_eq!(
            bits(v.plant.initial_position),
            bits(s.plant.initial_position)
        );
        assert_eq!(bits(v.plant.initial_euler), bits(s.plant.initial_euler));
        let mut expected = s.clone();
        expected.fleet = FleetConfig::default();
        expected.controller.kx1 = 7.0;
        assert_eq!(v, expected);
    }

    #[test]
    fn grid_offsets_fill_rows_of_columns() {
        let s = parse("[fleet]\nvehicles = 70\n").unwrap();
        let offsets = s.fleet.offsets();
        assert_eq!(offsets.len(), 70);
        assert_eq!(offsets[0], [0.0, 0.0, 0.0]);
        assert_eq!(offsets[1], [0.0, 1.5, 0.0]);
        assert_eq!(offsets[31], [0.0, 31.0 * 1.5, 0.0]);
        assert_eq!(offsets[32], [0.0, 0.0, 1.5]);
        assert_eq!(offsets[69], [0.0, 5.0 * 1.5, 2.0 * 1.5]);
        let specs = s.vehicle_specs().unwrap();
        assert_eq!(specs[69].offset, offsets[69]);
        assert_eq!(specs[69].scenario.plant.initial_position, offsets[69]);
        assert_eq!(specs[69].scenario.fleet, FleetConfig::default());
    }

    #[test]
    fn points_must_match_the_vehicle_count() {
        let e = invalid_field(
            "[fleet]\nvehicles = 3\nlayout = \"points\"\npoints = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]\n",
        );
        assert_eq!(e.field, "fleet.points");
        assert!(e.allowed.contains("exactly 3"), "{e}");
        let s = parse(
            "[fleet]\nvehicles = 2\nlayout = \"points\"\npoints = [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]\n",
        )
        .unwrap();
        let specs = s.vehicle_specs().unwrap();
        assert_eq!(specs[1].offset, [1.0, 2.0, 3.0]);
        assert_eq!(specs[1].scenario.plant.initial_position, [1.0, 2.0, 3.0]);
    }

    #[test]
    fn an_offset_below_the_ground_is_refused_naming_the_point() {
        let e = invalid_field(
            "[fleet]\nvehicles = 2\nlayout = \"points\"\npoints = [[0.0, 0.0, 0.0], [0.0, 0.0, -1.0]]\n",
        );
        assert_eq!(e.field, "fleet.points[1]");
        assert!(e.allowed.contains("plant.initial_position[2]"), "{e}");
    }

    #[test]
    fn bad_values_name_the_field() {
        for (text, field) in [
            ("[fleet]\nvehicles = 0\n", "fleet.vehicles"),
            ("[fleet]\nvehicles = 4097\n", "fleet.vehicles"),
            ("[fleet]\ncolumns = 0\n", "fleet.columns"),
            ("[fleet]\nspacing = [1.0, nan]\n", "fleet.spacing[1]"),
            ("[fleet]\nmin_separation = -1.0\n", "fleet.min_separation"),
            ("[fleet]\npoints = [[0.0, 0.0, 0.0]]\n", "fleet.points"),
            (
                "[fleet]\nlayout = \"points\"\npoints = [[0.0, inf, 0.0]]\n",
                "fleet.points[0][1]",
            ),
            (
                "[[fleet.sweep]]\nkey = \"controller.kx1\"\nvalues = [1.0, 2.0]\n",
                "fleet.sweep[0].values",
            ),
            (
                "[[fleet.sweep]]\nkey = \"controller.kx1\"\nfrom = 1.0\n",
                "fleet.sweep[0]",
            ),
            (
                "[[fleet.sweep]]\nkey = \"controller.kx1\"\nvalues = [1.0]\nfrom = 1.0\nto = 2.0\n",
                "fleet.sweep[0]",
            ),
            (
                "[[fleet.sweep]]\nkey = \"controller.kx1\"\nfrom = 1.0\nto = inf\n",
                "fleet.sweep[0].to",
            ),
            (
                "[[fleet.sweep]]\nkey = \"controller..kx1\"\nfrom = 1.0\nto = 2.0\n",
                "fleet.sweep[0].key",
            ),
            (
                "[[fleet.sweep]]\nkey = \"plant.wind\"\nfrom = 1.0\nto = 2.0\n\
                 [[fleet.sweep]]\nkey = \"vehicle.mass\"\nfrom = 1.0\nto = 2.0\n\
                 [[fleet.sweep]]\nkey = \"plant.wind.seed\"\nfrom = 1.0\nto = 2.0\n",
                "fleet.sweep[2].key",
            ),
        ] {
            let e = invalid_field(text);
            assert_eq!(e.field, field, "{text}: {e}");
            assert!(e.allowed.contains("must"), "{e}");
        }
    }

    #[test]
    fn sweep_values_and_ranges_set_each_vehicle() {
        let s = parse(
            "[fleet]\nvehicles = 4\n\
             [[fleet.sweep]]\nkey = \"controller.kx1\"\nvalues = [1.0, 2.0, 3.5, 4.0]\n\
             [[fleet.sweep]]\nkey = \"vehicle.mass\"\nfrom = 1.0\nto = 1.3\n\
             [[fleet.sweep]]\nkey = \"plant.wind.steady\"\n\
             values = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]]\n\
             [[fleet.sweep]]\nkey = \"controller.allocation\"\n\
             values = [\"none\", \"thrust-priority\", \"none\", \"none\"]\n\
             [[fleet.sweep]]\nkey = \"plant.substeps\"\nfrom = 1.0\nto = 4.0\n\
             [[fleet.sweep]]\nkey = \"plant.rotor_force_max\"\nfrom = 5.0\nto = 8.0\n\
             [plant.wind]\ndrag = 0.1\n",
        )
        .unwrap();
        let specs = s.vehicle_specs().unwrap();
        let kx1: Vec<f64> = specs.iter().map(|v| v.scenario.controller.kx1).collect();
        assert_eq!(kx1, [1.0, 2.0, 3.5, 4.0]);
        let mass: Vec<f64> = specs.iter().map(|v| v.scenario.vehicle.mass).collect();
        assert_eq!(mass, [1.0, 1.0 + 0.3 / 3.0, 1.0 + 0.3 * 2.0 / 3.0, 1.3]);
        assert_eq!(specs[2].scenario.plant.wind.steady, [0.0, 2.0, 0.0]);
        assert_eq!(specs[3].scenario.plant.wind.steady, [0.0, 0.0, 3.0]);
        assert_eq!(
            specs[1].scenario.controller.allocation,
            crate::config::Allocation::ThrustPriority
        );
        let substeps: Vec<u32> = specs.iter().map(|v| v.scenario.plant.substeps).collect();
        assert_eq!(substeps, [1, 2, 3, 4]);
        assert_eq!(specs[3].scenario.plant.rotor_force_max, Some(8.0));
        for v in &specs {
            assert_eq!(v.scenario.fleet, FleetConfig::default());
            assert_eq!(v.scenario.plant.wind.drag, 0.1);
            assert_eq!(v.scenario.planner, s.planner);
        }
        // One vehicle: the range gives `from`.
        let s = parse("[[fleet.sweep]]\nkey = \"controller.kx1\"\nfrom = 3.0\nto = 9.0\n").unwrap();
        assert_eq!(s.vehicle_specs().unwrap()[0].scenario.controller.kx1, 3.0);
    }

    #[test]
    fn shared_values_cannot_be_swept() {
        for key in [
            "planner.x",
            "planner.speed",
            "run.duration",
            "faults.state.drop_every",
            "fleet.vehicles",
            "plant.dt",
        ] {
            let e = invalid_field(&format!(
                "[[fleet.sweep]]\nkey = \"{key}\"\nfrom = 1.0\nto = 2.0\n"
            ));
            assert_eq!(e.field, "fleet.sweep[0].key", "{key}");
            assert!(e.allowed.contains("share one clock"), "{e}");
        }
    }

    #[test]
    fn unknown_keys_are_refused_naming_them() {
        for key in [
            "controller.kx9",
            "vehicle.mass.x",
            "plant.wnd.seed",
            "contoller.kx1",
        ] {
            let e = invalid_field(&format!(
                "[fleet]\nvehicles = 2\n[[fleet.sweep]]\nkey = \"controller.kx2\"\nfrom = 1.0\nto = 2.0\n\
                 [[fleet.sweep]]\nkey = \"{key}\"\nfrom = 1.0\nto = 2.0\n"
            ));
            assert_eq!(e.field, "fleet.sweep[1].key", "{key}: {e}");
            assert!(e.value.contains(key), "{e}");
            assert!(e.allowed.contains("no such key"), "{e}");
        }
    }

    #[test]
    fn invalid_swept_values_name_the_sweep_and_the_vehicle() {
        let e = invalid_field(
            "[fleet]\nvehicles = 5\n[[fleet.sweep]]\nkey = \"controller.kx1\"\n\
             values = [1.0, 2.0, 3.0, -1.0, 5.0]\n",
        );
        assert_eq!(e.field, "fleet.sweep[0].values[3]");
        assert_eq!(e.value, "-1.0");
        assert_eq!(
            e.allowed,
            "controller.kx1 = -1 is invalid: must be a finite number > 0"
        );
        let e = invalid_field(
            "[fleet]\nvehicles = 3\n[[fleet.sweep]]\nkey = \"vehicle.mass\"\nfrom = 1.0\nto = -1.0\n",
        );
        assert_eq!(e.field, "fleet.sweep[0] (vehicle 1)");
        assert!(e.allowed.starts_with("vehicle.mass = 0 is invalid"), "{e}");
        // A value of the wrong type.
        let e = invalid_field(
            "[fleet]\nvehicles = 2\n[[fleet.sweep]]\nkey = \"vehicle.mass\"\nvalues = [1.0, \"heavy\"]\n",
        );
        assert_eq!(e.field, "fleet.sweep[0].values[1]");
        assert!(e.allowed.contains("does not fit"), "{e}");
        // A fractional range on an integer key.
        let e = invalid_field(
            "[fleet]\nvehicles = 3\n[[fleet.sweep]]\nkey = \"plant.substeps\"\nfrom = 1.0\nto = 4.0\n",
        );
        assert_eq!(e.field, "fleet.sweep[0] (vehicle 1)", "{e}");
    }

    #[test]
    fn seeds_are_strided() {
        let s = parse(
            "[fleet]\nvehicles = 3\nseed_stride = 10\n[plant.wind]\nseed = 5\n\
             [plant.state_noise]\nseed = 7\n",
        )
        .unwrap();
        let specs = s.vehicle_specs().unwrap();
        let wind: Vec<u64> = specs.iter().map(|v| v.scenario.plant.wind.seed).collect();
        let noise: Vec<u64> = specs
            .iter()
            .map(|v| v.scenario.plant.state_noise.seed)
            .collect();
        assert_eq!(wind, [5, 15, 25]);
        assert_eq!(noise, [7, 17, 27]);
        let mut s = Scenario::paper();
        s.fleet.vehicles = 2;
        s.fleet.seed_stride = u64::MAX;
        let specs = s.vehicle_specs().unwrap();
        assert_eq!(specs[1].scenario.plant.wind.seed, 0);
        assert_eq!(specs[1].scenario.plant.state_noise.seed, 1);
    }

    #[test]
    fn parse_errors_carry_line_and_column() {
        for text in [
            "[fleet]\nvehicles = 2\nlayot = \"grid\"\n",
            "[fleet]\nvehicles = 2\nlayout = \"ring\"\n",
            "[fleet]\nvehicles = 2\n[[fleet.sweep]]\nky = \"controller.kx1\"\n",
        ] {
            let err = parse(text).unwrap_err();
            assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
            let err = err.to_string();
            assert!(err.contains("line 3") || err.contains("line 4"), "{err}");
            assert!(err.contains("column"), "{err}");
        }
    }

    #[test]
    fn expansion_of_a_thousand_vehicles_with_a_sweep() {
        let s = parse(
            "[fleet]\nvehicles = 1000\n[[fleet.sweep]]\nkey = \"controller.kx1\"\nfrom = 1.0\nto = 9.0\n",
        )
        .unwrap();
        let start = std::time::Instant::now();
        let specs = s.vehicle_specs().unwrap();
        let took = start.elapsed();
        println!("vehicle_specs, 1000 vehicles, one sweep: {took:?}");
        assert_eq!(specs.len(), 1000);
        assert_eq!(specs[999].scenario.controller.kx1, 9.0);
    }
}
