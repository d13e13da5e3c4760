//! Result files in the reference text formats (docs/experiments.md#reference-data-formats), plus summary JSON, spike
//! CSV and a text rendering of maps. Reusable by the map-store service.
use crate::controller::{NavError, Population, Spike, Summary};
use std::fmt::Write as _;
use std::path::Path;

/// Python `repr` of a float (what the reference files were written with).
pub fn py_float(v: f64) -> String {
    if v.is_nan() {
        return "nan".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { "inf".into() } else { "-inf".into() };
    }
    let a = v.abs();
    if a != 0.0 && !(1e-4..1e16).contains(&a) {
        // Rust gives the shortest round-trip digits like Python; only the exponent
        // spelling differs: 1e-5 → 1e-05, 1e16 → 1e+16.
        let s = format!("{v:e}");
        let (mant, exp) = s.split_once('e').unwrap_or((&s, "0"));
        let (sign, digits) = match exp.strip_prefix('-') {
            Some(d) => ('-', d),
            None => ('+', exp),
        };
        return format!("{mant}e{sign}{digits:0>2}");
    }
    let s = format!("{v:?}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

/// `final_map.txt` / `initial_map.txt`: `[[a, b], [c, d]]`, no trailing newline.
pub fn format_map(map: &[u8], width: u32, height: u32) -> String {
    let mut s = String::from("[");
    for y in 0..height as usize {
        if y > 0 {
            s.push_str(", ");
        }
        s.push('[');
        for x in 0..width as usize {
            if x > 0 {
                s.push_str(", ");
            }
            let _ = write!(s, "{}", map[y * width as usize + x]);
        }
        s.push(']');
    }
    s.push(']');
    s
}

/// `final_w.txt`: `[[cue, content, w], ...]`, no trailing newline.
pub fn format_weights(w: &[(u32, u32, f64)]) -> String {
    let mut s = String::from("[");
    for (i, (c, k, v)) in w.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        let _ = write!(s, "[{c}, {k}, {}]", py_float(*v));
    }
    s.push(']');
    s
}

/// `out_mem_spikes.txt` / `out_ppc_spikes.txt`: per neuron `0..n`, its spike ticks as
/// floats (ms).
pub fn format_spike_lists(spikes: &[Spike], pop: Population, n: u32) -> String {
    let mut per: Vec<Vec<u64>> = vec![Vec::new(); n as usize];
    for s in spikes.iter().filter(|s| s.pop == pop) {
        if let Some(v) = per.get_mut(s.neuron as usize) {
            v.push(s.tick);
        }
    }
    let mut s = String::from("[");
    for (i, v) in per.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push('[');
        for (j, t) in v.iter().enumerate() {
            if j > 0 {
                s.push_str(", ");
            }
            let _ = write!(s, "{t}.0");
        }
        s.push(']');
    }
    s.push(']');
    s
}

/// Spikes as CSV `population,neuron,tick`.
pub fn format_spikes_csv(spikes: &[Spike]) -> String {
    let mut s = String::from("population,neuron,tick\n");
    for sp in spikes {
        let _ = writeln!(s, "{},{},{}", sp.pop.name(), sp.neuron, sp.tick);
    }
    s
}

fn parse_err(what: &str, msg: String) -> NavError {
    NavError::Io {
        path: what.into(),
        msg,
    }
}

/// Parse a nested list of numbers (`[[1, 2.0], []]`) into rows of f64.
pub fn parse_nested(text: &str, what: &str) -> Result<Vec<Vec<f64>>, NavError> {
    let t = text.trim();
    let inner = t
        .strip_prefix('[')
        .and_then(|r| r.strip_suffix(']'))
        .ok_or_else(|| parse_err(what, "expected a list `[...]`".into()))?;
    let mut rows = Vec::new();
    let mut rest = inner.trim();
    while !rest.is_empty() {
        rest = rest.trim_start_matches(',').trim_start();
        if rest.is_empty() {
            break;
        }
        let body = rest
            .strip_prefix('[')
            .ok_or_else(|| parse_err(what, format!("expected `[` at `{:.20}`", rest)))?;
        let end = body
            .find(']')
            .ok_or_else(|| parse_err(what, "unterminated inner list".into()))?;
        let mut row = Vec::new();
        for item in body[..end].split(',') {
            let item = item.trim();
            if item.is_empty() {
                continue;
            }
            row.push(
                item.parse::<f64>()
                    .map_err(|e| parse_err(what, format!("bad number `{item}`: {e}")))?,
            );
        }
        rows.push(row);
        rest = body[end + 1..].trim_start();
    }
    Ok(rows)
}

/// Parse `final_map.txt` into a row-major flat map.
pub fn parse_map(text: &str, what: &str) -> Result<(Vec<u8>, u32, u32), NavError> {
    let rows = parse_nested(text, what)?;
    let h = rows.len() as u32;
    let w = rows.first().map(|r| r.len()).unwrap_or(0) as u32;
    let mut m = Vec::new();
    for (y, r) in rows.iter().enumerate() {
        if r.len() as u32 != w {
            return Err(parse_err(
                what,
                format!("row {y} has {} cells, expected {w}", r.len()),
            ));
        }
        for &v in r {
            if !(0.0..8.0).contains(&v) || v.fract() != 0.0 {
                return Err(parse_err(
                    what,
                    format!("row {y}: `{v}` is not a state id 0..7"),
                ));
            }
            m.push(v as u8);
        }
    }
    Ok((m, w, h))
}

/// Parse `final_w.txt`.
pub fn parse_weights(text: &str, what: &str) -> Result<Vec<(u32, u32, f64)>, NavError> {
    parse_nested(text, what)?
        .into_iter()
        .enumerate()
        .map(|(i, r)| match r.as_slice() {
            [c, k, w] => Ok((*c as u32, *k as u32, *w)),
            _ => Err(parse_err(
                what,
                format!("entry {i} has {} numbers, expected 3", r.len()),
            )),
        })
        .collect()
}

fn write(dir: &Path, name: &str, text: &str) -> Result<(), NavError> {
    let p = dir.join(name);
    std::fs::write(&p, text).map_err(|e| NavError::Io {
        path: p.display().to_string(),
        msg: e.to_string(),
    })
}

/// Everything a run leaves behind.
pub struct RunOutputs<'a> {
    pub width: u32,
    pub height: u32,
    pub cue_bits: u32,
    pub initial_map: &'a [u8],
    pub final_map: &'a [u8],
    pub weights: &'a [(u32, u32, f64)],
    pub spikes: &'a [Spike],
    pub summary: &'a Summary,
    /// Extra JSON merged into summary.json (world name, options).
    pub extra: serde_json::Value,
}

/// The result files of a run that depend only on the model, the world and the
/// options (no timing): what restarts, role swaps and replays must reproduce byte
/// for byte.
pub const RESULT_FILES: [&str; 6] = [
    "initial_map.txt",
    "final_map.txt",
    "final_w.txt",
    "out_mem_spikes.txt",
    "out_ppc_spikes.txt",
    "spikes.csv",
];

/// Write initial_map.txt, final_map.txt, final_w.txt, out_mem_spikes.txt,
/// out_ppc_spikes.txt, spikes.csv and summary.json into `dir` (created if needed).
pub fn write_run(dir: &Path, o: &RunOutputs) -> Result<Vec<String>, NavError> {
    std::fs::create_dir_all(dir).map_err(|e| NavError::Io {
        path: dir.display().to_string(),
        msg: e.to_string(),
    })?;
    write(
        dir,
        "initial_map.txt",
        &format_map(o.initial_map, o.width, o.height),
    )?;
    write(
        dir,
        "final_map.txt",
        &format_map(o.final_map, o.width, o.height),
    )?;
    write(dir, "final_w.txt", &format_weights(o.weights))?;
    write(
        dir,
        "out_mem_spikes.txt",
        &format_spike_lists(o.spikes, Population::Ol, o.cue_bits + 8),
    )?;
    write(
        dir,
        "out_ppc_spikes.txt",
        &format_spike_lists(o.spikes, Population::PpcOut, 4),
    )?;
    write(dir, "spikes.csv", &format_spikes_csv(o.spikes))?;
    let mut js =
        serde_json::to_value(o.summary).map_err(|e| parse_err("summary", e.to_string()))?;
    if let (Some(obj), Some(extra)) = (js.as_object_mut(), o.extra.as_object()) {
        for (k, v) in extra {
            obj.insert(k.clone(), v.clone());
        }
    }
    let text =
        serde_json::to_string_pretty(&js).map_err(|e| parse_err("summary", e.to_string()))?;
    write(dir, "summary.json", &(text + "\n"))?;
    Ok(RESULT_FILES
        .iter()
        .chain(&["summary.json"])
        .map(|s| s.to_string())
        .collect())
}

/// One character per state for the text grid.
pub const STATE_CHARS: [char; 8] = ['·', 'S', 'G', '+', 'X', 'o', '#', 'D'];

/// The map as an aligned text grid with a legend; path cells are bracketed.
pub fn render_grid(map: &[u8], width: u32, height: u32, path: &[u32]) -> String {
    let on_path: std::collections::HashSet<u32> = path.iter().copied().collect();
    let mut s = String::new();
    let _ = write!(s, "    ");
    for x in 0..width {
        let _ = write!(s, "{:>3}", x % 1000);
    }
    s.push('\n');
    for y in 0..height {
        let _ = write!(s, "{y:>3} ");
        for x in 0..width {
            let p = y * width + x + 1;
            let c = STATE_CHARS[map[(p - 1) as usize].min(7) as usize];
            if on_path.contains(&p) {
                let _ = write!(s, "[{c}]");
            } else {
                let _ = write!(s, " {c} ");
            }
        }
        s.push('\n');
    }
    s.push_str("legend: ");
    for k in vocab::CellState::ALL {
        let _ = write!(s, "{}={} ", STATE_CHARS[k as usize], k.label());
    }
    s.push_str(" [ ]=robot path\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn py_floats() {
        assert_eq!(py_float(0.0), "0.0");
        assert_eq!(py_float(6.0), "6.0");
        assert_eq!(py_float(1.69921875), "1.69921875");
        assert_eq!(py_float(4.296875), "4.296875");
        assert_eq!(py_float(0.00390625), "0.00390625");
        assert_eq!(py_float(1e-5), "1e-05");
        assert_eq!(py_float(1.5e-7), "1.5e-07");
        assert_eq!(py_float(1e16), "1e+16");
    }
    #[test]
    fn map_round_trip() {
        let m = [0, 5, 4, 5, 5, 4, 4, 5, 5, 4, 6, 0, 2, 3, 5, 0];
        let s = format_map(&m, 4, 4);
        assert_eq!(
            s,
            "[[0, 5, 4, 5], [5, 4, 4, 5], [5, 4, 6, 0], [2, 3, 5, 0]]"
        );
        assert_eq!(parse_map(&s, "x").unwrap(), (m.to_vec(), 4, 4));
        assert!(parse_map("[[0, 9]]", "x").is_err());
        assert!(parse_map("[[0, 1], [2]]", "x").is_err());
        assert!(parse_map("nope", "x").is_err());
    }
    #[test]
    fn weights_and_spikes_format() {
        let w = [(0, 0, 0.0), (1, 5, 6.0), (3, 5, 1.6953125)];
        let s = format_weights(&w);
        assert_eq!(s, "[[0, 0, 0.0], [1, 5, 6.0], [3, 5, 1.6953125]]");
        assert_eq!(parse_weights(&s, "x").unwrap(), w.to_vec());
        let sp = [
            Spike {
                tick: 11,
                pop: Population::Ol,
                neuron: 0,
            },
            Spike {
                tick: 14,
                pop: Population::Ol,
                neuron: 0,
            },
            Spike {
                tick: 15,
                pop: Population::Ol,
                neuron: 2,
            },
        ];
        assert_eq!(
            format_spike_lists(&sp, Population::Ol, 3),
            "[[11.0, 14.0], [], [15.0]]"
        );
    }
}
