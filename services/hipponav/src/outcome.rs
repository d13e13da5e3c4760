//! How a run ended, in words, and the exit code that goes with it (the same for
//! `hipponav run` and `hipponav launch`; codes in `runtime::exit` and README.md).
use nav::controller::Unachievable;
use runtime::exit;

/// The end of a run as the user is told it.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Reached {
        iterations: u64,
        ticks: u64,
    },
    Unachievable {
        why: String,
        iterations: u64,
    },
    /// `headline`: which process, how it ended; `cause`: its last error line.
    Failed {
        headline: String,
        cause: Option<String>,
        log: Option<String>,
        code: i32,
    },
    Interrupted,
    /// A run without a navigation summary (a manifest of other programs) that ended fine.
    Finished(String),
}

impl Verdict {
    pub fn exit_code(&self) -> i32 {
        match self {
            Verdict::Reached { .. } | Verdict::Finished(_) => exit::OK,
            Verdict::Unachievable { .. } => exit::UNACHIEVABLE,
            Verdict::Failed { code, .. } => *code,
            Verdict::Interrupted => exit::INTERRUPTED,
        }
    }

    /// The result block: the first line says it all, the others say why.
    pub fn lines(&self) -> Vec<String> {
        match self {
            Verdict::Reached { iterations, ticks } => vec![format!(
                "goal reached in {iterations} iterations ({:.1} s of simulated time)",
                *ticks as f64 / 1000.0
            )],
            Verdict::Unachievable { why, iterations } => {
                vec![format!(
                    "goal unachievable after {iterations} iterations: {why}"
                )]
            }
            Verdict::Failed {
                headline,
                cause,
                log,
                ..
            } => {
                let mut v = vec![format!("failed: {headline}")];
                if let Some(c) = cause {
                    v.push(format!("  cause: {c}"));
                }
                if let Some(l) = log {
                    v.push(format!("  log:   {l}"));
                }
                v
            }
            Verdict::Interrupted => vec!["interrupted (Ctrl-C / SIGTERM): no result".into()],
            Verdict::Finished(s) => vec![format!("finished: {s}")],
        }
    }
}

/// Why the controller gave up, in words (no Rust debug text).
pub fn unachievable_words(reason: Option<&Unachievable>) -> String {
    match reason {
        Some(Unachievable::Repeats) => {
            "the robot kept returning to the same cells (the controller's repeat limit): \
             every way out of the explored area is blocked"
                .into()
        }
        Some(Unachievable::IterationCap(n)) => {
            format!("the iteration cap of {n} was reached first (raise it with --max-iterations)")
        }
        Some(Unachievable::Stuck(why)) => format!("stuck: {why}"),
        Some(Unachievable::NoPath) => {
            "no path: the wave from the goal does not reach the robot, even through unexplored cells (the known obstacles cut it off)".into()
        }
        None => "no reason recorded".into(),
    }
}

/// The verdict of a navigation summary (`summary.json` of `run` or the map-store).
pub fn from_summary(s: &nav::Summary) -> Verdict {
    if s.goal_reached {
        Verdict::Reached {
            iterations: s.iterations,
            ticks: s.ticks,
        }
    } else {
        Verdict::Unachievable {
            why: unachievable_words(s.reason.as_ref()),
            iterations: s.iterations,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_not_debug_text() {
        let w = unachievable_words(Some(&Unachievable::Stuck("no free neighbour".into())));
        assert_eq!(w, "stuck: no free neighbour");
        assert!(!unachievable_words(Some(&Unachievable::Repeats)).contains("Repeats"));
        let v = Verdict::Unachievable {
            why: w,
            iterations: 4,
        };
        assert_eq!(v.exit_code(), 2);
        assert_eq!(
            v.lines(),
            vec!["goal unachievable after 4 iterations: stuck: no free neighbour"]
        );
    }
}
