//! The wire contract for other languages, written from the Rust definitions: a C header
//! (`include/quadsim/contract.h`) and a Python module (`python/quadsim/contract.py`), with the
//! same sample types, field names, units, iceoryx2 type names, service names, flags, contract
//! version and QoS settings as `shared_types` and [`crate::ipc`]. `quadsim contract` prints or
//! writes them; the default suite checks that the committed files are what these functions
//! write, and each file checks its own layout (C: static assertions, Python: a check at import)
//! against the sizes and offsets taken from Rust.

use shared_types::wire::{FieldLayout, Layout, LAYOUTS};
use shared_types::{saturation, services};
use std::fmt::Write;

/// A named constant of the contract.
#[derive(Debug, Clone, Copy)]
pub enum Value {
    Int(u64),
    Text(&'static str),
}

/// One exported constant: its name (without a language's prefix), value and doc.
#[derive(Debug, Clone, Copy)]
pub struct Constant {
    pub name: &'static str,
    pub value: Value,
    pub doc: &'static str,
}

const fn int(name: &'static str, value: u64, doc: &'static str) -> Constant {
    Constant {
        name,
        value: Value::Int(value),
        doc,
    }
}

const fn text(name: &'static str, value: &'static str, doc: &'static str) -> Constant {
    Constant {
        name,
        value: Value::Text(value),
        doc,
    }
}

/// Every exported constant, in the order the files list them.
pub fn constants() -> Vec<Constant> {
    use crate::ipc;
    use shared_types as w;
    vec![
        int(
            "CONTRACT_VERSION",
            w::CONTRACT_VERSION as u64,
            "Version of the wire layout; peers refuse a mismatch.",
        ),
        int(
            "FLAG_END_OF_RUN",
            w::FLAG_END_OF_RUN as u64,
            "Header.flags: the last sample of the run; the receiver should finish and exit.",
        ),
        int(
            "FLAG_LOCKSTEP",
            w::FLAG_LOCKSTEP as u64,
            "Header.flags: the sample was produced in lockstep mode.",
        ),
        int(
            "OUTCOME_ON_TIME",
            w::OUTCOME_ON_TIME as u64,
            "CycleReport.outcome: the command answering the state was applied on time.",
        ),
        int(
            "OUTCOME_HELD",
            w::OUTCOME_HELD as u64,
            "CycleReport.outcome: no timely command; the plant held the previous one.",
        ),
        int(
            "NO_DURATION",
            w::NO_DURATION,
            "Marks an absent duration in a CycleReport.",
        ),
        int(
            "SATURATION_THRUST_MIN",
            saturation::THRUST_MIN as u64,
            "ActuatorCommand.saturation: u1 was raised to the minimum collective thrust.",
        ),
        int(
            "SATURATION_TILT_THETA",
            saturation::TILT_THETA as u64,
            "ActuatorCommand.saturation: s_theta_ref was clipped to the maximum tilt.",
        ),
        int(
            "SATURATION_TILT_PHI",
            saturation::TILT_PHI as u64,
            "ActuatorCommand.saturation: s_phi_ref was clipped to the maximum tilt.",
        ),
        int(
            "SATURATION_COSINE_GUARD",
            saturation::COSINE_GUARD as u64,
            "ActuatorCommand.saturation: a cosine in a denominator was clamped away from zero.",
        ),
        int(
            "SATURATION_ROTOR_LIMIT",
            saturation::ROTOR_LIMIT as u64,
            "ActuatorCommand.saturation: a rotor force was clipped to the actuator limits.",
        ),
        int(
            "SATURATION_FAILSAFE",
            saturation::FAILSAFE as u64,
            "ActuatorCommand.saturation: the plant's failsafe produced the command.",
        ),
        int(
            "HEALTH_LYAPUNOV_Z",
            w::health::LYAPUNOV_Z as u64,
            "ActuatorCommand.health: V_z grew beyond the decay the design predicts.",
        ),
        int(
            "HEALTH_LYAPUNOV_X",
            w::health::LYAPUNOV_X as u64,
            "ActuatorCommand.health: V_x (x and theta) grew beyond the predicted decay.",
        ),
        int(
            "HEALTH_LYAPUNOV_Y",
            w::health::LYAPUNOV_Y as u64,
            "ActuatorCommand.health: V_y (y and phi) grew beyond the predicted decay.",
        ),
        int(
            "HEALTH_LYAPUNOV_PSI",
            w::health::LYAPUNOV_PSI as u64,
            "ActuatorCommand.health: V_psi grew beyond the decay the design predicts.",
        ),
        text(
            "SERVICE_STATE",
            services::STATE,
            "State samples, plant -> controller, recorder (N entries).",
        ),
        text(
            "SERVICE_STATE_EVENT",
            services::STATE_EVENT,
            "Event notified after each state sample.",
        ),
        text(
            "SERVICE_COMMAND",
            services::COMMAND,
            "Command samples, controller -> plant (N entries, or some of them).",
        ),
        text(
            "SERVICE_COMMAND_EVENT",
            services::COMMAND_EVENT,
            "Event notified after each command sample.",
        ),
        text(
            "SERVICE_REFERENCE",
            services::REFERENCE,
            "Reference samples, planner -> controller, ahead of time (1 entry).",
        ),
        text(
            "SERVICE_REFERENCE_EVENT",
            services::REFERENCE_EVENT,
            "Event notified after references are published.",
        ),
        text(
            "SERVICE_REFERENCE_REQUEST",
            services::REFERENCE_REQUEST,
            "Reference requests, controller -> planner (1 entry).",
        ),
        text(
            "SERVICE_REFERENCE_REQUEST_EVENT",
            services::REFERENCE_REQUEST_EVENT,
            "Event notified after each request.",
        ),
        text(
            "SERVICE_CYCLE",
            services::CYCLE,
            "Cycle reports, plant -> recorders (N entries).",
        ),
        text(
            "SERVICE_SENSORS",
            services::SENSORS,
            "Sensor samples, plant -> estimator, recorder (N entries), before each state.",
        ),
        text(
            "SERVICE_SENSORS_EVENT",
            services::SENSORS_EVENT,
            "Event notified after each sensor sample.",
        ),
        text(
            "SERVICE_ESTIMATE",
            services::ESTIMATE,
            "Estimated states (VehicleState), estimator -> controller, recorder (N entries).",
        ),
        text(
            "SERVICE_ESTIMATE_EVENT",
            services::ESTIMATE_EVENT,
            "Event notified after each estimate sample.",
        ),
        text(
            "SERVICE_ESTIMATE_STATUS",
            services::ESTIMATE_STATUS,
            "Estimator status samples, estimator -> plant, recorder (N entries).",
        ),
        int(
            "SENSOR_IMU",
            w::sensor::IMU as u64,
            "SensorSample.present: an IMU sample (gyroscope and accelerometer).",
        ),
        int(
            "SENSOR_BAROMETER",
            w::sensor::BAROMETER as u64,
            "SensorSample.present: a barometer sample.",
        ),
        int(
            "SENSOR_MAGNETOMETER",
            w::sensor::MAGNETOMETER as u64,
            "SensorSample.present: a magnetometer sample.",
        ),
        int(
            "SENSOR_FIX",
            w::sensor::FIX as u64,
            "SensorSample.present: a position fix.",
        ),
        int(
            "SENSOR_IMU_SATURATED",
            w::sensor::IMU_SATURATED as u64,
            "SensorSample.present: an IMU axis was at its full-scale range.",
        ),
        text(
            "DEFAULT_PREFIX",
            services::DEFAULT_PREFIX,
            "The iceoryx2 prefix of a run when none is given.",
        ),
        text(
            "ATTRIBUTE_VEHICLES",
            ipc::VEHICLES_KEY,
            "Service attribute: the fleet size N of the run (decimal).",
        ),
        int(
            "MAX_PUBLISHERS",
            ipc::MAX_PUBLISHERS as u64,
            "QoS of every publish-subscribe service.",
        ),
        int(
            "MAX_SUBSCRIBERS",
            ipc::MAX_SUBSCRIBERS as u64,
            "QoS of every publish-subscribe service.",
        ),
        int("MAX_NODES", ipc::MAX_NODES as u64, "QoS of every service."),
        int(
            "MAX_BORROWED_SAMPLES",
            ipc::MAX_BORROWED_SAMPLES as u64,
            "QoS of every publish-subscribe service.",
        ),
        int(
            "EVENT_MAX_LISTENERS",
            ipc::EVENT_MAX_LISTENERS as u64,
            "QoS of every event service.",
        ),
        int(
            "EVENT_MAX_NOTIFIERS",
            ipc::EVENT_MAX_NOTIFIERS as u64,
            "QoS of every event service.",
        ),
        int(
            "STATE_BUFFER",
            ipc::STATE_BUFFER as u64,
            "Subscriber buffer of the state service for N = 1 (see buffer_for).",
        ),
        int(
            "COMMAND_BUFFER",
            ipc::COMMAND_BUFFER as u64,
            "Subscriber buffer of the command service for N = 1.",
        ),
        int(
            "REFERENCE_BUFFER",
            ipc::REFERENCE_BUFFER as u64,
            "Subscriber buffer of the reference service.",
        ),
        int(
            "CYCLE_BUFFER",
            ipc::CYCLE_BUFFER as u64,
            "Subscriber buffer of the cycle-report service for N = 1.",
        ),
        int(
            "SENSOR_BUFFER",
            ipc::SENSOR_BUFFER as u64,
            "Subscriber buffer of the sensor, estimate and estimator-status services for N = 1.",
        ),
        int(
            "REQUEST_BUFFER",
            ipc::REQUEST_BUFFER as u64,
            "Subscriber buffer of the request service.",
        ),
        int(
            "SERVICE_BUDGET_BYTES",
            ipc::SERVICE_BUDGET_BYTES as u64,
            "Shared memory a service's subscriber buffers may take together.",
        ),
        int(
            "MIN_BUFFER",
            ipc::MIN_BUFFER as u64,
            "The smallest subscriber buffer of a large fleet's service.",
        ),
    ]
}

/// The primitive a field is made of, and how many of it.
fn element(ty: &str) -> (&str, usize) {
    let t = ty.trim();
    if let Some(inner) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        if let Some((elem, n)) = inner.split_once(';') {
            if let Ok(n) = n.trim().parse() {
                return (elem.trim(), n);
            }
        }
    }
    (t, 1)
}

fn c_type(elem: &str) -> String {
    match elem {
        "u32" => "uint32_t".into(),
        "u64" => "uint64_t".into(),
        "f64" => "double".into(),
        other => format!("quadsim_{other}"),
    }
}

fn py_type(elem: &str) -> String {
    match elem {
        "u32" => "ctypes.c_uint32".into(),
        "u64" => "ctypes.c_uint64".into(),
        "f64" => "ctypes.c_double".into(),
        other => other.into(),
    }
}

/// A field's name in Python (`from` is a keyword there).
pub fn py_field(name: &str) -> String {
    match name {
        "from" | "in" | "is" | "and" | "or" | "not" | "class" | "def" | "for" | "if" => {
            format!("{name}_")
        }
        n => n.into(),
    }
}

/// A Rust doc comment as plain text: the intra-doc link brackets dropped.
fn plain(doc: &[&str]) -> String {
    doc.iter()
        .map(|l| l.trim())
        .collect::<Vec<_>>()
        .join(" ")
        .replace("[`", "`")
        .replace("`]", "`")
        .trim()
        .to_string()
}

const GENERATED: &str = "GENERATED by `cargo run --release -p quadsim -- contract \
--write` from shared-types/src/wire.rs, shared-types/src/services.rs and runtime/src/ipc.rs: \
do not edit; the default test suite fails when this file and the Rust definitions differ.";

fn wrap(text: &str, width: usize, prefix: &str) -> String {
    let mut out = String::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty() && prefix.len() + line.len() + 1 + word.len() > width {
            let _ = writeln!(out, "{prefix}{line}");
            line.clear();
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        let _ = writeln!(out, "{prefix}{line}");
    }
    out
}

/// `text` as a C comment at `indent`: `/* ... */`, continued lines ` * `.
fn c_comment(text: &str, indent: &str) -> String {
    let body = wrap(text, 96, &format!("{indent} * "));
    let mut lines: Vec<String> = body.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return String::new();
    }
    let first = format!(
        "{indent}/* {}",
        lines[0].trim_start_matches(&format!("{indent} * "))
    );
    lines[0] = first;
    let mut out = lines.join("\n");
    out.push_str(" */\n");
    out
}

/// The C header (C11 or C++11 and later).
pub fn c_header() -> String {
    let mut h = String::new();
    h.push_str("/*\n");
    h.push_str(&wrap(
        "The quadsim wire contract for C and C++: the samples that travel through iceoryx2 \
         between the plant, the controller and the planner, the names of their services and \
         the settings every peer must open them with.",
        96,
        " * ",
    ));
    h.push_str(" *\n");
    h.push_str(&wrap(GENERATED, 96, " * "));
    h.push_str(" */\n");
    h.push_str("#ifndef QUADSIM_CONTRACT_H\n#define QUADSIM_CONTRACT_H\n\n");
    h.push_str("#include <stddef.h>\n#include <stdint.h>\n\n");
    h.push_str("#ifdef __cplusplus\n#define QUADSIM_STATIC_ASSERT(c, m) static_assert(c, m)\n");
    h.push_str("#define QUADSIM_ALIGNOF(t) alignof(t)\n#else\n");
    h.push_str("#define QUADSIM_STATIC_ASSERT(c, m) _Static_assert(c, m)\n");
    h.push_str("#define QUADSIM_ALIGNOF(t) _Alignof(t)\n#endif\n\n");
    for c in constants() {
        h.push_str(&c_comment(c.doc, ""));
        match c.value {
            Value::Int(v) if v > u64::from(u32::MAX) => {
                let _ = writeln!(h, "#define QUADSIM_{} UINT64_C({v})", c.name);
            }
            Value::Int(v) => {
                let _ = writeln!(h, "#define QUADSIM_{} {v}u", c.name);
            }
            Value::Text(s) => {
                let _ = writeln!(h, "#define QUADSIM_{} \"{s}\"", c.name);
            }
        }
    }
    for l in LAYOUTS {
        h.push('\n');
        let _ = writeln!(
            h,
            "/* iceoryx2 type name of quadsim_{}: services match on it, its size and alignment. */",
            l.name
        );
        let _ = writeln!(
            h,
            "#define QUADSIM_TYPE_NAME_{} \"{}\"",
            upper(l.name),
            l.type_name
        );
        h.push_str(&c_comment(&plain(l.doc), ""));
        let _ = writeln!(h, "typedef struct quadsim_{} {{", l.name);
        for f in l.fields {
            if !f.doc.is_empty() {
                h.push_str(&c_comment(&plain(f.doc), "    "));
            }
            let (elem, n) = element(f.ty);
            if n > 1 || f.ty.trim().starts_with('[') {
                let _ = writeln!(h, "    {} {}[{n}];", c_type(elem), f.name);
            } else {
                let _ = writeln!(h, "    {} {};", c_type(elem), f.name);
            }
        }
        let _ = writeln!(h, "}} quadsim_{};", l.name);
        let _ = writeln!(
            h,
            "QUADSIM_STATIC_ASSERT(sizeof(quadsim_{0}) == {1}, \"quadsim_{0}: {1} bytes in Rust\");",
            l.name, l.size
        );
        let _ = writeln!(
            h,
            "QUADSIM_STATIC_ASSERT(QUADSIM_ALIGNOF(quadsim_{0}) == {1}, \"quadsim_{0}: alignment {1} in Rust\");",
            l.name, l.align
        );
        for f in l.fields {
            let _ = writeln!(
                h,
                "QUADSIM_STATIC_ASSERT(offsetof(quadsim_{0}, {1}) == {2}, \"quadsim_{0}.{1}: offset {2} in Rust\");",
                l.name, f.name, f.offset
            );
        }
    }
    h.push_str("\n#endif /* QUADSIM_CONTRACT_H */\n");
    h
}

fn upper(camel: &str) -> String {
    let mut out = String::new();
    for (i, ch) in camel.chars().enumerate() {
        if ch.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(ch.to_ascii_uppercase());
    }
    out
}

fn py_layout(l: &Layout) -> String {
    let fields: Vec<String> = l
        .fields
        .iter()
        .map(|f: &FieldLayout| format!("\"{}\": ({}, {})", py_field(f.name), f.offset, f.size))
        .collect();
    format!(
        "    \"{}\": ({}, {}, {{{}}}),\n",
        l.name,
        l.size,
        l.align,
        fields.join(", ")
    )
}

/// The Python module (ctypes; Python 3.8 and later).
pub fn python() -> String {
    let mut p = String::new();
    p.push_str("\"\"\"The quadsim wire contract for Python.\n\n");
    p.push_str(&wrap(
        "The samples that travel through iceoryx2 between the plant, the controller and the \
         planner, as ctypes structures that map a sample in shared memory in place, the names \
         of their services and the settings every peer must open them with. Importing the \
         module checks every structure's size, alignment and field offsets against the \
         layout taken from Rust.",
        96,
        "",
    ));
    p.push('\n');
    p.push_str(&wrap(GENERATED, 96, ""));
    p.push_str("\"\"\"\n\nimport ctypes\n\n");
    for c in constants() {
        p.push_str(&wrap(c.doc, 96, "# "));
        match c.value {
            Value::Int(v) => {
                let _ = writeln!(p, "{} = {v}", c.name);
            }
            Value::Text(s) => {
                let _ = writeln!(p, "{} = \"{s}\"", c.name);
            }
        }
    }
    p.push_str(
        "\n\ndef buffer_for(base, entries, entry_bytes):\n    \
         \"\"\"Subscriber buffer (samples) of a service whose samples are `entries` entries of\n    \
         `entry_bytes` each, for the N = 1 depth `base` (runtime::ipc::buffer_for).\"\"\"\n    \
         sample = max(entries, 1) * max(entry_bytes, 1)\n    \
         fit = SERVICE_BUDGET_BYTES // (MAX_SUBSCRIBERS * sample)\n    \
         return max(min(MIN_BUFFER, base), min(fit, base))\n",
    );
    for l in LAYOUTS {
        let _ = write!(p, "\n\nclass {}(ctypes.Structure):\n", l.name);
        let doc = plain(l.doc);
        let _ = writeln!(p, "    \"\"\"{}\"\"\"\n", doc.replace('"', "'"));
        p.push_str("    _fields_ = [\n");
        for f in l.fields {
            if !f.doc.is_empty() {
                p.push_str(&wrap(&plain(f.doc), 96, "        # "));
            }
            let (elem, n) = element(f.ty);
            let ty = if f.ty.trim().starts_with('[') {
                format!("{} * {n}", py_type(elem))
            } else {
                py_type(elem)
            };
            let _ = writeln!(p, "        (\"{}\", {ty}),", py_field(f.name));
        }
        p.push_str("    ]\n\n    @staticmethod\n    def type_name():\n");
        let _ = writeln!(
            p,
            "        \"\"\"The iceoryx2 type name: services match on it, the size and the alignment.\"\"\"\n        return \"{}\"",
            l.type_name
        );
    }
    p.push_str("\n\nTYPES = (");
    p.push_str(
        &LAYOUTS
            .iter()
            .map(|l| l.name)
            .collect::<Vec<_>>()
            .join(", "),
    );
    p.push_str(")\n\n# The layout in Rust: type -> (size, alignment, {field: (offset, size)}).\nLAYOUT = {\n");
    for l in LAYOUTS {
        p.push_str(&py_layout(l));
    }
    p.push_str("}\n");
    p.push_str(
        "\n\ndef check(layout=None):\n    \
         \"\"\"Raises ImportError naming the first structure or field whose size, alignment or\n    \
         offset differs from `layout` (default: LAYOUT, Rust's).\"\"\"\n    \
         layout = LAYOUT if layout is None else layout\n    \
         for t in TYPES:\n        \
         if t.__name__ not in layout:\n            \
         raise ImportError(f\"quadsim contract: {t.__name__} is not in the Rust layout\")\n        \
         size, align, fields = layout[t.__name__]\n        \
         if ctypes.sizeof(t) != size or ctypes.alignment(t) != align:\n            \
         raise ImportError(\n                \
         f\"quadsim contract: {t.__name__} is {ctypes.sizeof(t)} bytes, alignment \"\n                \
         f\"{ctypes.alignment(t)} here; {size}, {align} in Rust\"\n            \
         )\n        \
         names = [name for name, _ in t._fields_]\n        \
         if names != list(fields):\n            \
         raise ImportError(\n                \
         f\"quadsim contract: {t.__name__} has fields {names} here; {list(fields)} in Rust\"\n            \
         )\n        \
         for name, (offset, fsize) in fields.items():\n            \
         got = getattr(t, name)\n            \
         if got.offset != offset or got.size != fsize:\n                \
         raise ImportError(\n                    \
         f\"quadsim contract: {t.__name__}.{name} at offset {got.offset}, {got.size} bytes \"\n                    \
         f\"here; {offset}, {fsize} in Rust\"\n                \
         )\n\n\n\
         check()\n\n\
         if __name__ == \"__main__\":\n    \
         print(f\"quadsim contract v{CONTRACT_VERSION}: {len(TYPES)} types agree with Rust\")\n",
    );
    p
}

/// The layout as JSON (for checks and other generators).
pub fn json() -> String {
    let types: Vec<serde_json::Value> = LAYOUTS
        .iter()
        .map(|l| {
            serde_json::json!({
                "name": l.name,
                "type_name": l.type_name,
                "size": l.size,
                "align": l.align,
                "fields": l.fields.iter().map(|f| serde_json::json!({
                    "name": f.name,
                    "python_name": py_field(f.name),
                    "type": f.ty,
                    "offset": f.offset,
                    "size": f.size,
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    let constants: serde_json::Map<String, serde_json::Value> = constants()
        .into_iter()
        .map(|c| {
            let v = match c.value {
                Value::Int(v) => serde_json::json!(v),
                Value::Text(s) => serde_json::json!(s),
            };
            (c.name.to_string(), v)
        })
        .collect();
    let mut s = serde_json::to_string_pretty(&serde_json::json!({
        "types": types,
        "constants": constants,
    }))
    .unwrap_or_default();
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_cover_each_type_without_gaps_but_alignment_padding() {
        for l in LAYOUTS {
            let mut end = 0;
            for f in l.fields {
                assert!(f.offset >= end, "{}.{} overlaps", l.name, f.name);
                assert!(f.offset - end < 8, "{}.{}: a gap before it", l.name, f.name);
                end = f.offset + f.size;
            }
            assert_eq!(l.size, end.div_ceil(l.align) * l.align, "{}", l.name);
        }
    }

    #[test]
    fn array_fields_parse_and_keywords_are_renamed() {
        assert_eq!(element("[f64; 3]"), ("f64", 3));
        assert_eq!(element("u64"), ("u64", 1));
        assert_eq!(py_field("from"), "from_");
        assert_eq!(upper("VehicleState"), "VEHICLE_STATE");
    }
}
