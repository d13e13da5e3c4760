//! Who publishes and who subscribes which topic, as the manifest declares it
//! (`publishes` / `subscribes` per process), checked before anything starts:
//! every subscription of an active process has an active publisher, and the
//! topics listed in `[topics] one_publisher` have exactly one (two cores
//! answering the same grant would interleave two clocks). `hipponav launch
//! --dry-run` prints the graph.
use crate::manifest::{ManifestError, ProcSpec};
use serde::Deserialize;
use std::collections::BTreeMap;

/// The `[topics]` table.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicRules {
    /// Topics that must have exactly one active publisher.
    #[serde(default)]
    pub one_publisher: Vec<String>,
}

/// Subscriptions that match any topic (a bridge that forwards everything).
pub const ANY: &str = "*";

/// Publishers and subscribers of one topic, in process-name order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Edges {
    pub publishers: Vec<String>,
    pub subscribers: Vec<String>,
}

/// The topic graph of some processes: topic → its publishers and subscribers.
/// Wildcard subscribers are listed under every topic.
pub fn graph<'a>(procs: impl IntoIterator<Item = &'a ProcSpec>) -> BTreeMap<String, Edges> {
    let procs: Vec<&ProcSpec> = procs.into_iter().collect();
    let mut g: BTreeMap<String, Edges> = BTreeMap::new();
    for p in &procs {
        for t in &p.publishes {
            g.entry(t.clone())
                .or_default()
                .publishers
                .push(p.name.clone());
        }
        for t in p.subscribes.iter().filter(|t| *t != ANY) {
            g.entry(t.clone())
                .or_default()
                .subscribers
                .push(p.name.clone());
        }
    }
    for p in procs
        .iter()
        .filter(|p| p.subscribes.iter().any(|t| t == ANY))
    {
        for e in g.values_mut() {
            e.subscribers.push(p.name.clone());
        }
    }
    for e in g.values_mut() {
        e.publishers.sort();
        e.publishers.dedup();
        e.subscribers.sort();
        e.subscribers.dedup();
    }
    g
}

/// Check the declared topics of the active processes. Manifests that declare no
/// topics at all are not checked. `err(key, message)` builds the error.
pub fn check<'a>(
    rules: &TopicRules,
    procs: impl IntoIterator<Item = &'a ProcSpec>,
    err: impl Fn(String, String) -> ManifestError,
) -> Result<(), ManifestError> {
    let procs: Vec<&ProcSpec> = procs.into_iter().collect();
    if procs
        .iter()
        .all(|p| p.publishes.is_empty() && p.subscribes.is_empty())
    {
        return Ok(());
    }
    let g = graph(procs.iter().copied());
    for p in &procs {
        for (i, t) in p.subscribes.iter().enumerate() {
            if t == ANY {
                continue;
            }
            if g.get(t).is_none_or(|e| e.publishers.is_empty()) {
                return Err(err(
                    format!("process.{}.subscribes[{i}]", p.name),
                    format!(
                        "no active process publishes {t:?} (publishers: {})",
                        publishers_list(&g)
                    ),
                ));
            }
        }
    }
    for (i, t) in rules.one_publisher.iter().enumerate() {
        let pubs = g.get(t).map(|e| e.publishers.clone()).unwrap_or_default();
        if pubs.len() != 1 {
            return Err(err(
                format!("topics.one_publisher[{i}]"),
                format!(
                    "{t:?} must have exactly one publisher among the active processes, has {}{}",
                    pubs.len(),
                    if pubs.is_empty() {
                        String::new()
                    } else {
                        format!(" ({})", pubs.join(", "))
                    }
                ),
            ));
        }
    }
    Ok(())
}

fn publishers_list(g: &BTreeMap<String, Edges>) -> String {
    let v: Vec<String> = g
        .iter()
        .filter(|(_, e)| !e.publishers.is_empty())
        .map(|(t, e)| format!("{t} by {}", e.publishers.join("+")))
        .collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// The graph as aligned text lines: `topic  publishers -> subscribers`.
pub fn format(g: &BTreeMap<String, Edges>) -> Vec<String> {
    let w = g.keys().map(String::len).max().unwrap_or(0);
    g.iter()
        .map(|(t, e)| {
            let subs = if e.subscribers.is_empty() {
                "(no subscriber)".to_string()
            } else {
                e.subscribers.join(", ")
            };
            format!("{t:<w$}  {} -> {subs}", e.publishers.join(", "))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifest::{BinSearch, Manifest};
    use std::path::Path;

    fn plan_err(text: &str) -> Result<crate::manifest::Plan, String> {
        let m = Manifest::parse(text, Path::new("t.toml")).unwrap();
        let bins = BinSearch {
            dirs: vec![],
            allow_missing: true,
        };
        m.resolve(None, &bins).map_err(|e| e.to_string())
    }

    const TWO: &str = r#"
[topics]
one_publisher = ["core/spikes"]
[roles]
core = "a"
[process.a]
role = "core"
publishes = ["core/spikes"]
subscribes = ["core/grant"]
[process.b]
role = "core"
publishes = ["core/spikes"]
subscribes = ["core/grant"]
[process.p]
publishes = ["core/grant"]
subscribes = ["core/spikes"]
[process.bridge]
subscribes = ["*"]
"#;

    #[test]
    fn declared_topics_are_checked_and_graphed() {
        let plan = plan_err(TWO).unwrap();
        let g = graph(&plan.processes);
        assert_eq!(g["core/spikes"].publishers, ["a"]);
        assert_eq!(g["core/spikes"].subscribers, ["bridge", "p"]);
        assert_eq!(g["core/grant"].subscribers, ["a", "bridge"]);
        let lines = format(&g);
        assert_eq!(lines[1], "core/spikes  a -> bridge, p");

        // a second core in the same topics
        let e =
            plan_err(&TWO.replace("[process.b]\nrole = \"core\"\n", "[process.b]\n")).unwrap_err();
        assert!(
            e.contains("topics.one_publisher[0]: \"core/spikes\" must have exactly one publisher among the active processes, has 2 (a, b)"),
            "{e}"
        );
        // nobody publishes what p needs
        let e = plan_err(&TWO.replace(
            "subscribes = [\"core/spikes\"]",
            "subscribes = [\"map/ack\"]",
        ))
        .unwrap_err();
        assert!(
            e.contains("process.p.subscribes[0]: no active process publishes \"map/ack\""),
            "{e}"
        );
    }
}
