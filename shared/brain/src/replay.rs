//! STDP replay (docs/experiments.md#reference-data-formats): rebuild the CA3cue / CA3cont spike trains behind a
//! recorded `out_mem_spikes.txt` and drive the CA3 plastic projection with them.
//! CA3cue p−1 fired 2 ticks before each OL cue tick (p decoded from the cue bits
//! firing in that tick) and CA3cont k 2 ticks before each OL content k tick.

use crate::{memory, Layout};
use snn::{Connector, Network, Receptor, Synapse};

/// Spike trains: one list of ticks per neuron.
pub type Trains = Vec<Vec<u64>>;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{what}: byte {pos}: {why}")]
    Parse {
        what: String,
        pos: usize,
        why: String,
    },
    #[error(
        "{what}: expected {want} spike lists (B + 8 OL neurons for a {w}x{h} grid), found {got}"
    )]
    Shape {
        what: String,
        want: usize,
        got: usize,
        w: u32,
        h: u32,
    },
    #[error("{what}: OL neuron {neuron}: spike time {t} is not a whole tick >= 2")]
    BadTime { what: String, neuron: usize, t: f64 },
    #[error("{what}: tick {tick}: cue bits decode to position {p}, outside 1..={n}")]
    BadPosition {
        what: String,
        tick: u64,
        p: u32,
        n: u32,
    },
    #[error("{0}")]
    Build(#[from] crate::BuildError),
}

/// Parse a Python-style list of lists of numbers (`[[1.0, 2.0], [], ...]`).
pub fn parse_spike_lists(text: &str, what: &str) -> Result<Vec<Vec<f64>>, ReplayError> {
    let b = text.as_bytes();
    let mut i = 0;
    let err = |pos: usize, why: &str| ReplayError::Parse {
        what: what.into(),
        pos,
        why: why.into(),
    };
    let ws = |i: &mut usize| {
        while *i < b.len() && (b[*i] as char).is_whitespace() {
            *i += 1;
        }
    };
    ws(&mut i);
    if i >= b.len() || b[i] != b'[' {
        return Err(err(i, "expected '[' opening the list of spike lists"));
    }
    i += 1;
    let mut out = Vec::new();
    loop {
        ws(&mut i);
        if i < b.len() && b[i] == b']' {
            i += 1;
            break;
        }
        if i >= b.len() || b[i] != b'[' {
            return Err(err(i, "expected '[' opening a spike list or ']'"));
        }
        i += 1;
        let mut l = Vec::new();
        loop {
            ws(&mut i);
            if i < b.len() && b[i] == b']' {
                i += 1;
                break;
            }
            let s = i;
            while i < b.len() && matches!(b[i], b'0'..=b'9' | b'.' | b'-' | b'+' | b'e' | b'E') {
                i += 1;
            }
            let tok = std::str::from_utf8(&b[s..i]).map_err(|_| err(s, "bad UTF-8"))?;
            let x: f64 = tok
                .parse()
                .map_err(|_| err(s, &format!("expected a number, found {tok:?}")))?;
            l.push(x);
            ws(&mut i);
            if i < b.len() && b[i] == b',' {
                i += 1;
            } else if !(i < b.len() && b[i] == b']') {
                return Err(err(i, "expected ',' or ']' in a spike list"));
            }
        }
        out.push(l);
        ws(&mut i);
        if i < b.len() && b[i] == b',' {
            i += 1;
        } else if !(i < b.len() && b[i] == b']') {
            return Err(err(i, "expected ',' or ']' after a spike list"));
        }
    }
    ws(&mut i);
    if i != b.len() {
        return Err(err(i, "trailing characters after the list"));
    }
    Ok(out)
}

/// CA3cue (per cue index) and CA3cont (per content) spike trains behind OL spikes.
pub fn reconstruct(
    l: &Layout,
    ol: &[Vec<f64>],
    what: &str,
) -> Result<(Trains, Trains), ReplayError> {
    let b = l.cue_bits as usize;
    if ol.len() != b + 8 {
        return Err(ReplayError::Shape {
            what: what.into(),
            want: b + 8,
            got: ol.len(),
            w: l.width,
            h: l.height,
        });
    }
    let mut ticks = vec![Vec::new(); b + 8];
    for (n, ts) in ol.iter().enumerate() {
        for &t in ts {
            if !(t.is_finite() && t.fract() == 0.0 && t >= 2.0) {
                return Err(ReplayError::BadTime {
                    what: what.into(),
                    neuron: n,
                    t,
                });
            }
            ticks[n].push(t as u64);
        }
    }
    // cue ticks -> position
    let mut cue_at: std::collections::BTreeMap<u64, u32> = Default::default();
    for (bit, ts) in ticks.iter().take(b).enumerate() {
        for &t in ts {
            *cue_at.entry(t).or_insert(0) |= 1 << bit;
        }
    }
    let mut cue = vec![Vec::new(); l.positions() as usize];
    for (&t, &p) in &cue_at {
        if p == 0 || p > l.positions() {
            return Err(ReplayError::BadPosition {
                what: what.into(),
                tick: t,
                p,
                n: l.positions(),
            });
        }
        cue[p as usize - 1].push(t - 2);
    }
    let cont = (0..8)
        .map(|k| ticks[b + k].iter().map(|t| t - 2).collect())
        .collect();
    Ok((cue, cont))
}

/// Drive the CA3 plastic projection (as built by the memory) with the given trains
/// and return the final weights in final_w.txt order.
pub fn run_stdp(
    l: &Layout,
    cue: Vec<Vec<u64>>,
    cont: Vec<Vec<u64>>,
) -> Result<Vec<(u32, u32, f64)>, ReplayError> {
    let end = cue
        .iter()
        .chain(cont.iter())
        .flatten()
        .copied()
        .max()
        .unwrap_or(0)
        + 2;
    let mut net = Network::new();
    let e = |x: snn::BuildError| ReplayError::Build(crate::BuildError::Net(x));
    net.spike_array("CA3cue", cue).map_err(e)?;
    net.spike_array("CA3cont", cont).map_err(e)?;
    let p = memory::stdp_params(l.positions());
    let proj = net
        .projection(
            "CA3cue",
            "CA3cont",
            Connector::AllToAll,
            Synapse::Stdp(p),
            Receptor::Excitatory,
        )
        .map_err(e)?;
    net.run(end);
    Ok(net.weights(proj))
}

/// The whole replay from the text of an out_mem_spikes.txt.
pub fn replay_text(
    l: &Layout,
    text: &str,
    what: &str,
) -> Result<Vec<(u32, u32, f64)>, ReplayError> {
    let ol = parse_spike_lists(text, what)?;
    let (cue, cont) = reconstruct(l, &ol, what)?;
    run_stdp(l, cue, cont)
}

/// A float as Python's `repr` prints it (shortest round-trip, `x.0` for integers,
/// exponent form below 1e-4 or from 1e16 on).
pub fn py_float(x: f64) -> String {
    if x == 0.0 {
        return if x.is_sign_negative() {
            "-0.0".into()
        } else {
            "0.0".into()
        };
    }
    let a = x.abs();
    if !(1e-4..1e16).contains(&a) {
        // Rust: 1.5e-5 → Python: 1.5e-05
        let s = format!("{x:e}");
        let (m, ex) = s.split_once('e').unwrap_or((&s, "0"));
        let exn: i32 = ex.parse().unwrap_or(0);
        let sign = if exn < 0 { '-' } else { '+' };
        return format!("{m}e{sign}{:02}", exn.abs());
    }
    let s = format!("{x:?}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

/// Weights in the final_w.txt text format: `[[0, 0, 0.0], [0, 1, 0.0], ...]`.
pub fn format_weights(w: &[(u32, u32, f64)]) -> String {
    let items: Vec<String> = w
        .iter()
        .map(|(c, k, x)| format!("[{c}, {k}, {}]", py_float(*x)))
        .collect();
    format!("[{}]", items.join(", "))
}

/// Parse final_w.txt text into (cue, content, w) triples.
pub fn parse_weights(text: &str, what: &str) -> Result<Vec<(u32, u32, f64)>, ReplayError> {
    let l = parse_spike_lists(text, what)?;
    l.iter()
        .enumerate()
        .map(|(i, e)| {
            if e.len() != 3
                || e[0].fract() != 0.0
                || e[1].fract() != 0.0
                || e[0] < 0.0
                || e[1] < 0.0
            {
                return Err(ReplayError::Parse {
                    what: what.into(),
                    pos: i,
                    why: format!("entry #{i} is not [cue, content, w]"),
                });
            }
            Ok((e[0] as u32, e[1] as u32, e[2]))
        })
        .collect()
}
