//! Why an episode ended, in words, the same in every output: the JSON that
//! `switchpush live` / `switchpush episode` print, the episode a worker
//! uploads (and so the stored episode), the task's error, and the log.
//!
//! - An **aborted** episode always has a non-empty reason: core's
//!   `Episode::abort_reason`, or, should a plant ever abort without one, a
//!   sentence saying so ([`abort_reason`]).
//! - An episode that ended at the **decision limit** or **out of the
//!   workspace** gets a `reason` too ([`end_reason`]), with the final error
//!   or where the object left.
//! - [`annotate`] writes `end`, `reason` and (aborted only) `abort_reason`
//!   into an episode's JSON; [`log_end`] logs every end that is not a
//!   success (`warn` for an abort).

use serde_json::json;
use switchpush_core::executor::{Episode, EpisodeEnd};

/// What an aborted episode without a reason from its plant says.
pub const NO_REASON: &str = "aborted, but the plant gave no reason";

/// Why an aborted episode was aborted (never empty); `None` when it was
/// not aborted.
pub fn abort_reason(e: &Episode) -> Option<String> {
    if e.end != EpisodeEnd::Aborted {
        return None;
    }
    match e.abort_reason.as_deref().map(str::trim) {
        Some(r) if !r.is_empty() => Some(r.to_string()),
        _ => Some(NO_REASON.to_string()),
    }
}

/// `end` as the JSON says it (`success`, `decision_limit`, ...).
pub fn end_name(end: EpisodeEnd) -> &'static str {
    match end {
        EpisodeEnd::Success => "success",
        EpisodeEnd::OutOfWorkspace => "out_of_workspace",
        EpisodeEnd::DecisionLimit => "decision_limit",
        EpisodeEnd::Aborted => "aborted",
    }
}

/// Position (m) and angle (rad, wrapped) error of the final pose.
fn final_error(e: &Episode) -> (f64, f64) {
    let [x, y, t] = e.final_pose;
    let [gx, gy, gt] = e.goal;
    ((x - gx).hypot(y - gy), switchpush_core::wrap_angle(t - gt).abs())
}

/// Why an episode that did not succeed ended, in words; `None` for a
/// success.
pub fn end_reason(e: &Episode) -> Option<String> {
    let (dp, da) = final_error(e);
    match e.end {
        EpisodeEnd::Success => None,
        EpisodeEnd::Aborted => abort_reason(e),
        EpisodeEnd::DecisionLimit => Some(format!(
            "decision limit: {} decisions without reaching the goal; final error {:.1} mm, {:.2}°",
            e.decisions,
            dp * 1e3,
            da.to_degrees()
        )),
        EpisodeEnd::OutOfWorkspace => Some(format!(
            "out of workspace: the object's origin left the workspace at ({:.4}, {:.4}) after {} decisions",
            e.final_pose[0], e.final_pose[1], e.decisions
        )),
    }
}

/// Writes `end`, `reason` (every end but success) and `abort_reason`
/// (aborted only, never empty) into an episode's JSON object, replacing
/// what was there.
pub fn annotate(v: &mut serde_json::Value, e: &Episode) {
    let Some(map) = v.as_object_mut() else {
        return;
    };
    map.insert("end".into(), json!(end_name(e.end)));
    map.remove("reason");
    map.remove("abort_reason");
    if let Some(r) = end_reason(e) {
        map.insert("reason".into(), json!(r));
    }
    if let Some(r) = abort_reason(e) {
        map.insert("abort_reason".into(), json!(r));
    }
}

/// Logs an episode's end when it is not a success: `warn` for an abort,
/// `info` otherwise. `what` says which episode (e.g. `live episode on cell
/// c1`).
pub fn log_end(what: &str, e: &Episode) {
    match (abort_reason(e), end_reason(e)) {
        (Some(reason), _) => tracing::warn!(end = "aborted", "{what} aborted: {reason}"),
        (None, Some(reason)) => tracing::info!(end = end_name(e.end), "{what} ended: {reason}"),
        (None, None) => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use switchpush_core::executor::{Executor, GreedySelector};
    use switchpush_core::{Object, Pose};

    /// A real (short) simulated episode, its end then set by hand.
    fn episode(end: EpisodeEnd, abort: Option<&str>) -> Episode {
        let exec = Executor::new(Object::builtin("T").unwrap(), Default::default()).unwrap();
        // Already at the goal: no rounds, a success.
        let mut e = exec
            .run_episode(
                Pose::new(0.0, 0.0, 0.0),
                Pose::new(0.0, 0.0, 0.0),
                &mut GreedySelector,
                1,
            )
            .unwrap();
        assert_eq!(e.end, EpisodeEnd::Success);
        e.end = end;
        e.success = end == EpisodeEnd::Success;
        e.final_pose = [0.003, 0.004, 0.1];
        e.abort_reason = abort.map(str::to_string);
        e
    }

    #[test]
    fn every_end_but_success_has_a_reason_and_only_an_abort_an_abort_reason() {
        let ok = episode(EpisodeEnd::Success, None);
        assert_eq!((end_reason(&ok), abort_reason(&ok)), (None, None));
        let mut v = json!({"success": true, "reason": "stale", "abort_reason": ""});
        annotate(&mut v, &ok);
        assert_eq!(v, json!({"success": true, "end": "success"}));

        let limit = episode(EpisodeEnd::DecisionLimit, None);
        let r = end_reason(&limit).unwrap();
        assert!(
            r.starts_with("decision limit:") && r.contains("5.0 mm") && r.contains("5.73°"),
            "{r}"
        );
        let mut v = json!({});
        annotate(&mut v, &limit);
        assert_eq!(v["end"], "decision_limit");
        assert_eq!(v["reason"], r.as_str());
        assert!(v.get("abort_reason").is_none());

        let out = episode(EpisodeEnd::OutOfWorkspace, None);
        assert!(end_reason(&out).unwrap().starts_with("out of workspace: "));

        let aborted = episode(EpisodeEnd::Aborted, Some("cell lost: no heartbeat"));
        let mut v = json!({});
        annotate(&mut v, &aborted);
        assert_eq!(v["end"], "aborted");
        assert_eq!(v["abort_reason"], "cell lost: no heartbeat");
        assert_eq!(v["reason"], "cell lost: no heartbeat");
    }

    #[test]
    fn an_abort_without_a_reason_still_says_so() {
        for missing in [None, Some(""), Some("  ")] {
            let e = episode(EpisodeEnd::Aborted, missing);
            assert_eq!(abort_reason(&e).as_deref(), Some(NO_REASON));
        }
    }
}
