//! Reading a flight log back (any run's `flight.mcap`, finished or cut short by a kill).

use super::{topics, LogError};
use mcap::read::Options;
use plant::trajectory::Row;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

pub use crate::figures::Tree;

/// A gap recorded in `/quadsim/gap`.
#[derive(Debug, Clone, PartialEq)]
pub struct Gap {
    pub topic: String,
    pub expected_seq: u64,
    pub received_seq: u64,
    pub missing: u64,
}

/// What a flight log holds, decoded.
#[derive(Debug, Clone, Default)]
pub struct Flight {
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Lowest and highest MCAP sequence number per topic (completeness: `hi - lo + 1`
    /// messages were sent on a topic numbered consecutively).
    pub sequences: BTreeMap<String, (u64, u64)>,
    /// The trajectory.csv rows: state k with the command applied after it.
    pub rows: Vec<Row>,
    pub trees: Vec<Tree>,
    /// Reference path in the x-y plane (from `/scene/path`).
    pub path: Vec<[f64; 2]>,
    /// Per-cycle latencies in us: round trip, plant wake jitter, deadline slack.
    pub round_trip_us: Vec<f64>,
    pub wake_jitter_us: Vec<f64>,
    pub deadline_slack_us: Vec<f64>,
    pub gaps: Vec<Gap>,
    /// The run description of `/quadsim/run`.
    pub run: Value,
    /// The file had no summary (its writer was killed); `read_error` says where it stopped.
    pub truncated: bool,
    pub read_error: Option<String>,
}

fn f(v: &Value, key: &str) -> f64 {
    v.pointer(key).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn xyz(v: &Value, key: &str) -> [f64; 3] {
    [
        f(v, &format!("{key}/x")),
        f(v, &format!("{key}/y")),
        f(v, &format!("{key}/z")),
    ]
}

#[derive(Clone, Copy)]
struct StateRec {
    t: f64,
    position: [f64; 3],
    euler: [f64; 3],
}

#[derive(Clone, Copy)]
struct CommandRec {
    reference: [f64; 4],
    u: [f64; 4],
}

/// Reads the log `path` and its later segments (`flight.001.mcap`, ... see
/// [`super::segments`]) as one; a file cut short is read up to its last complete chunk.
pub fn read_flight(path: &Path) -> Result<Flight, LogError> {
    let mut flight = Flight::default();
    let mut states: BTreeMap<u64, StateRec> = BTreeMap::new();
    let mut commands: BTreeMap<u64, CommandRec> = BTreeMap::new();
    let mut outcomes: BTreeMap<u64, bool> = BTreeMap::new();
    // Path messages by their index: every segment repeats the ones its window overlaps.
    let mut path_parts: BTreeMap<u64, Vec<[f64; 2]>> = BTreeMap::new();
    for file in super::segments(path) {
        let bytes = std::fs::read(&file).map_err(|source| LogError::Io {
            path: file.display().to_string(),
            source,
        })?;
        flight.truncated |= mcap::read::footer(&bytes).is_err();
        read_file(
            &bytes,
            &mut flight,
            &mut states,
            &mut commands,
            &mut outcomes,
            &mut path_parts,
        )?;
    }
    // Path parts in order; each repeats the previous one's last point.
    for points in path_parts.values() {
        let skip = usize::from(!flight.path.is_empty());
        flight.path.extend(points.iter().skip(skip));
    }
    // Rows: every state whose cycle was settled, with the command held after it.
    let mut held = CommandRec {
        reference: [0.0; 4],
        u: [0.0; 4],
    };
    for (seq, applied) in &outcomes {
        let Some(s) = states.get(seq) else { continue };
        if *applied {
            if let Some(c) = commands.get(seq) {
                held = *c;
            }
        }
        flight.rows.push(Row {
            t: s.t,
            position: s.position,
            euler: s.euler,
            reference: held.reference,
            u: held.u,
        });
    }
    Ok(flight)
}

fn read_file(
    bytes: &[u8],
    flight: &mut Flight,
    states: &mut BTreeMap<u64, StateRec>,
    commands: &mut BTreeMap<u64, CommandRec>,
    outcomes: &mut BTreeMap<u64, bool>,
    path_parts: &mut BTreeMap<u64, Vec<[f64; 2]>>,
) -> Result<(), LogError> {
    let stream = mcap::MessageStream::new_with_options(bytes, Options::IgnoreEndMagic.into())?;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                flight.truncated = true;
                flight.read_error = Some(e.to_string());
                break;
            }
        };
        let topic = m.channel.topic.clone();
        *flight.counts.entry(topic.clone()).or_insert(0) += 1;
        let seq = u64::from(m.sequence);
        flight
            .sequences
            .entry(topic.clone())
            .and_modify(|(lo, hi)| {
                *lo = (*lo).min(seq);
                *hi = (*hi).max(seq);
            })
            .or_insert((seq, seq));
        let v: Value = serde_json::from_slice(&m.data)?;
        match topic.as_str() {
            topics::STATE => {
                let seq = v["seq"].as_u64().unwrap_or(0);
                let e = &v["euler"];
                states.insert(
                    seq,
                    StateRec {
                        t: f(&v, "/t"),
                        position: xyz(&v, "/position"),
                        euler: [f(e, "/phi"), f(e, "/theta"), f(e, "/psi")],
                    },
                );
            }
            topics::COMMAND => {
                let seq = v["seq"].as_u64().unwrap_or(0);
                let r = &v["reference"];
                commands.insert(
                    seq,
                    CommandRec {
                        reference: [f(r, "/x"), f(r, "/y"), f(r, "/z"), f(r, "/psi")],
                        u: [f(&v, "/u1"), f(&v, "/u2"), f(&v, "/u3"), f(&v, "/u4")],
                    },
                );
            }
            topics::CYCLE => {
                let seq = v["seq"].as_u64().unwrap_or(0);
                outcomes.insert(seq, v["outcome"] == "on_time");
                for (key, list) in [
                    ("round_trip_us", &mut flight.round_trip_us),
                    ("wake_jitter_us", &mut flight.wake_jitter_us),
                    ("deadline_slack_us", &mut flight.deadline_slack_us),
                ] {
                    if let Some(x) = v[key].as_f64() {
                        list.push(x);
                    }
                }
            }
            topics::GAP => flight.gaps.push(Gap {
                topic: v["topic"].as_str().unwrap_or("?").to_string(),
                expected_seq: v["expected_seq"].as_u64().unwrap_or(0),
                received_seq: v["received_seq"].as_u64().unwrap_or(0),
                missing: v["missing"].as_u64().unwrap_or(0),
            }),
            topics::SCENE => {
                if let Some(trees) = v["trees"].as_array() {
                    flight.trees = trees
                        .iter()
                        .map(|t| Tree {
                            centre: [f(t, "/centre/x"), f(t, "/centre/y")],
                            size: [f(t, "/size/x"), f(t, "/size/y")],
                        })
                        .collect();
                }
            }
            topics::PATH => {
                if let Some(points) = v
                    .pointer("/entities/0/lines/0/points")
                    .and_then(Value::as_array)
                {
                    path_parts.insert(
                        u64::from(m.sequence),
                        points.iter().map(|p| [f(p, "/x"), f(p, "/y")]).collect(),
                    );
                }
            }
            // The first segment's run description (later ones add their index).
            topics::RUN if flight.run.is_null() => flight.run = v,
            _ => {}
        }
    }
    Ok(())
}
