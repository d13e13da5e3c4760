//! Line-oriented codec fixture for the byte-compatibility tests against the
//! reference implementation (tests/python/spinnaker_eieio_compat.py).
//!
//! Each stdin line is one request, each stdout line one answer:
//! * `decode <kind> <hex>` → JSON of the decoded message (`{"error": …, "offset": n}`
//!   on a parse error), kind ∈ `eieio`, `sdp` (2-byte padded SDP with EIEIO
//!   payload), `scp` (IP tag set request), `scp_reply`;
//! * `encode <json>` → hex of the encoded message (JSON as `decode` prints it);
//! * `db <json>` → what the host side reads from a tool-chain database
//!   (`{"path": …, "inject": label, "lpg": label, "outputs": [labels]}`).
use eieio::data::{DataBuilder, DataHeader, EieioType, PrefixType};
use eieio::sdp::{IpTagSet, ScpRequest, ScpResponse, SdpDatagram, SdpHeader};
use eieio::{Command, Message};
use serde_json::{json, Value};
use std::io::{BufRead, Write};

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Result<Vec<u8>, String> {
    let s = s.trim();
    if !s.len().is_multiple_of(2) {
        return Err("odd number of hex digits".into());
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).map_err(|e| format!("hex at {i}: {e}")))
        .collect()
}

fn err(e: eieio::ParseError) -> Value {
    json!({"error": e.to_string(), "offset": e.offset()})
}

fn eieio_json(b: &[u8]) -> Value {
    match Message::parse(b) {
        Ok(Message::Data(m)) => {
            let h = m.header;
            json!({
                "kind": "data",
                "eieio_type": h.eieio_type, "tag": h.tag, "prefix": h.prefix,
                "prefix_type": h.prefix_type, "payload_base": h.payload_base,
                "is_time": h.is_time, "count": h.count,
                "raw": (0..m.len()).filter_map(|i| m.raw(i)).map(|(k, p)| json!([k, p])).collect::<Vec<_>>(),
                "elements": m.iter().map(|e| json!([e.key, e.payload])).collect::<Vec<_>>(),
            })
        }
        Ok(Message::Command(c)) => {
            let mut v = json!({"kind": "command", "id": c.id(), "name": c.name()});
            match c {
                Command::Database { path } => v["path"] = json!(path),
                Command::Other { payload, .. } => v["payload"] = json!(hex(payload)),
                _ => {}
            }
            v
        }
        Err(e) => err(e),
    }
}

fn sdp_json(h: &SdpHeader) -> Value {
    json!({"flags": h.flags, "tag": h.tag, "dest_port": h.dest_port, "dest_cpu": h.dest_cpu,
           "src_port": h.src_port, "src_cpu": h.src_cpu, "dest_x": h.dest_x, "dest_y": h.dest_y,
           "src_x": h.src_x, "src_y": h.src_y})
}

fn decode(kind: &str, b: &[u8]) -> Value {
    match kind {
        "eieio" => eieio_json(b),
        "sdp" => match SdpDatagram::parse(b) {
            Ok(d) => {
                json!({"kind": "sdp", "sdp": sdp_json(&d.header), "payload": eieio_json(d.payload)})
            }
            Err(e) => err(e),
        },
        "scp" => match ScpRequest::parse(b).and_then(|r| Ok((r, IpTagSet::from_request(&r)?))) {
            Ok((r, t)) => {
                json!({"kind": "iptag_set", "sdp": sdp_json(&r.sdp), "x": t.x, "y": t.y, "host": t.host.to_string(),
                                 "port": t.port, "tag": t.tag, "strip": t.strip, "use_sender": t.use_sender, "sequence": t.sequence})
            }
            Err(e) => err(e),
        },
        "scp_reply" => match ScpResponse::parse(b) {
            Ok(r) => {
                json!({"kind": "scp_reply", "sdp": sdp_json(&r.sdp), "result": r.result, "sequence": r.sequence,
                            "ok_like_live_event_connection": eieio::sdp::looks_like_scp_ok(b)})
            }
            Err(e) => err(e),
        },
        _ => json!({"error": format!("unknown decode kind {kind:?}")}),
    }
}

fn u(v: &Value, k: &str) -> Result<u64, String> {
    v.get(k)
        .and_then(Value::as_u64)
        .ok_or_else(|| format!("field {k:?}: expected an unsigned integer"))
}

fn encode_eieio(v: &Value) -> Result<Vec<u8>, String> {
    match v.get("kind").and_then(Value::as_str) {
        Some("data") => {
            let t: EieioType = serde_json::from_value(v["eieio_type"].clone())
                .map_err(|e| format!("eieio_type: {e}"))?;
            let mut h = DataHeader::new(t);
            h.tag = v.get("tag").and_then(Value::as_u64).unwrap_or(0) as u8;
            h.prefix = v.get("prefix").and_then(Value::as_u64).map(|p| p as u16);
            if let Some(pt) = v.get("prefix_type").filter(|x| !x.is_null()) {
                h.prefix_type = serde_json::from_value::<PrefixType>(pt.clone())
                    .map_err(|e| format!("prefix_type: {e}"))?;
            }
            h.payload_base = v
                .get("payload_base")
                .and_then(Value::as_u64)
                .map(|p| p as u32);
            h.is_time = v.get("is_time").and_then(Value::as_bool).unwrap_or(false);
            let mut b = DataBuilder::new(h);
            for e in v
                .get("elements")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
            {
                let k = e.get(0).and_then(Value::as_u64).ok_or("element key")? as u32;
                match e.get(1).and_then(Value::as_u64) {
                    Some(p) => b.add_key_payload(k, p as u32),
                    None => b.add_key(k),
                }
                .map_err(|e| e.to_string())?;
            }
            b.finish().map_err(|e| e.to_string())
        }
        Some("command") => {
            let id = u(v, "id")? as u16;
            let path = v.get("path").and_then(Value::as_str);
            Ok(match id {
                1 => Command::Database { path },
                10 => Command::PauseStop,
                11 => Command::StartResume,
                _ => {
                    let p = unhex(v.get("payload").and_then(Value::as_str).unwrap_or(""))?;
                    return Ok(Command::Other { id, payload: &p }.encode());
                }
            }
            .encode())
        }
        other => Err(format!("unknown kind {other:?}")),
    }
}

fn encode(v: &Value) -> Result<Vec<u8>, String> {
    match v.get("kind").and_then(Value::as_str) {
        Some("sdp_inject") => {
            let inner = encode_eieio(&v["payload"])?;
            Ok(SdpDatagram::encode(
                &SdpHeader::injection(u(v, "x")? as u8, u(v, "y")? as u8, u(v, "p")? as u8),
                &inner,
            ))
        }
        Some("iptag_set") => {
            Ok(
                IpTagSet::to_sender(u(v, "x")? as u8, u(v, "y")? as u8, u(v, "tag")? as u8)
                    .encode(),
            )
        }
        Some("scp_ok_for") => {
            let req = unhex(
                v.get("request")
                    .and_then(Value::as_str)
                    .ok_or("request hex")?,
            )?;
            let r = ScpRequest::parse(&req).map_err(|e| e.to_string())?;
            Ok(r.reply(eieio::sdp::RC_OK, 0))
        }
        _ => encode_eieio(v),
    }
}

fn db_json(v: &Value) -> Result<Value, String> {
    let path = v.get("path").and_then(Value::as_str).ok_or("path")?;
    let s = |k: &str| {
        v.get(k)
            .and_then(Value::as_str)
            .map(str::to_string)
            .ok_or(format!("field {k:?}"))
    };
    let db = eieio::db::Database::open(std::path::Path::new(path)).map_err(|e| e.to_string())?;
    let e = |e: eieio::db::DbError| e.to_string();
    let inject = s("inject")?;
    let place = db.placements(&inject).map_err(e)?;
    let ip = match place.first() {
        Some(&(x, y, _)) => db.ip_address(x, y).map_err(e)?,
        None => None,
    };
    let keys = db.atom_to_key(&inject).map_err(e)?;
    let mut outs = serde_json::Map::new();
    for l in v
        .get("outputs")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(Value::as_str)
    {
        let lo = db.live_output(l, &s("lpg")?).map_err(e)?;
        let k = db.atom_to_key(l).map_err(e)?;
        outs.insert(
            l.to_string(),
            json!({
                "live_output": lo.map(|o| json!({"ip_address": o.ip_address, "port": o.port, "strip_sdp": o.strip_sdp,
                    "board_address": o.board_address, "tag": o.tag, "chip_x": o.chip_x, "chip_y": o.chip_y})),
                "atom_to_key": k.iter().map(|(a, k)| json!([a, k])).collect::<Vec<_>>(),
            }),
        );
    }
    Ok(json!({
        "runtime": db.config("runtime").map_err(e)?,
        "machine_time_step": db.config("machine_time_step").map_err(e)?,
        "inject": {"placements": place, "ip_address": ip, "atom_to_key": keys.iter().map(|(a, k)| json!([a, k])).collect::<Vec<_>>()},
        "outputs": outs,
    }))
}

fn main() {
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let Ok(line) = line else { break };
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let (cmd, rest) = line.split_once(' ').unwrap_or((line, ""));
        let answer = match cmd {
            "decode" => {
                let (kind, h) = rest.split_once(' ').unwrap_or((rest, ""));
                match unhex(h) {
                    Ok(b) => decode(kind, &b).to_string(),
                    Err(e) => json!({"error": e}).to_string(),
                }
            }
            "encode" => match serde_json::from_str::<Value>(rest)
                .map_err(|e| e.to_string())
                .and_then(|v| encode(&v))
            {
                Ok(b) => hex(&b),
                Err(e) => format!("error: {e}"),
            },
            "db" => match serde_json::from_str::<Value>(rest)
                .map_err(|e| e.to_string())
                .and_then(|v| db_json(&v))
            {
                Ok(v) => v.to_string(),
                Err(e) => json!({"error": e}).to_string(),
            },
            _ => format!("error: unknown request {cmd:?}"),
        };
        if writeln!(out, "{answer}").and_then(|_| out.flush()).is_err() {
            break;
        }
    }
}
