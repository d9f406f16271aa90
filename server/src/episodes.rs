//! Stored episodes: checking an uploaded one (its trajectory, rounds and
//! abort reason) into a [`NewEpisode`], and a stored record back into the
//! API's [`Episode`].

use crate::error::{ApiError, echo};
use crate::store::{StoreError, valid_name};
use crate::types::*;

/// Most points an uploaded trajectory may have.
pub const MAX_TRAJECTORY_POINTS: usize = 200_000;

/// A trajectory point as uploaded (core's `TrajectoryPoint` as JSON).
/// Other keys of a point are dropped.
#[derive(Debug, Clone, Copy, serde::Deserialize, serde::Serialize)]
struct UploadedPoint {
    t: f64,
    pose: [f64; 3],
    pusher: [f64; 2],
    round: u32,
}

/// The stored trajectory document: `{"trajectory": [...], "rounds": [...]}`.
#[derive(Debug, Default, serde::Deserialize)]
#[serde(default)]
struct StoredTrajectory {
    trajectory: Vec<UploadedPoint>,
    rounds: serde_json::Value,
}

/// The API's view of a stored episode; a listed record (no
/// `trajectory_json`) has no rounds and no trajectory.
pub fn episode_out(r: &EpisodeRecord) -> Result<Episode, ApiError> {
    let (rounds_json, trajectory) = if r.trajectory_json.is_empty() {
        (String::new(), Vec::new())
    } else {
        let stored: StoredTrajectory = serde_json::from_str(&r.trajectory_json).map_err(|e| {
            ApiError::from(StoreError::Corrupt {
                what: "episode trajectory",
                message: format!("episode {}: {e}", r.id),
            })
        })?;
        let rounds = match stored.rounds {
            serde_json::Value::Null => "[]".to_string(),
            v => v.to_string(),
        };
        let points = stored
            .trajectory
            .iter()
            .map(|p| TrajectoryPoint {
                t: p.t,
                pose: Pose {
                    x: p.pose[0],
                    y: p.pose[1],
                    theta: p.pose[2],
                },
                pusher: Vec2 {
                    x: p.pusher[0],
                    y: p.pusher[1],
                },
                round: p.round,
            })
            .collect();
        (rounds, points)
    };
    Ok(Episode {
        id: r.id.clone(),
        task_id: r.task_id.clone(),
        object: r.object.clone(),
        object_version: r.object_version,
        live: r.live,
        cell_id: r.cell_id.clone(),
        success: r.success,
        abort_reason: r.abort_reason.clone(),
        metrics_json: r.metrics_json.clone(),
        rounds_json,
        // Rows stored before the count had a column have 0 there.
        trajectory_points: if r.trajectory_json.is_empty() {
            r.trajectory_points
        } else {
            trajectory.len() as u32
        },
        trajectory,
        created_unix_ms: r.created_unix_ms,
        attempt: r.attempt,
        index: r.index,
    })
}

/// Why an uploaded episode was aborted, as stored: the upload's
/// `abort_reason`, else `episode_json`'s `abort_reason`, else (when
/// `episode_json.end` is `"aborted"`) a note that the worker gave none, so
/// an aborted episode is never stored without a reason. Empty when it was
/// not aborted.
fn stored_abort_reason(given: &str, episode: &serde_json::Map<String, serde_json::Value>) -> Result<String, ApiError> {
    let from_json = match episode.get("abort_reason") {
        None | Some(serde_json::Value::Null) => "",
        Some(serde_json::Value::String(s)) => s.trim(),
        Some(_) => return Err(ApiError::invalid("episode_json.abort_reason", "must be a string")),
    };
    let aborted = episode.get("end").and_then(|v| v.as_str()) == Some("aborted");
    let reason = if !given.trim().is_empty() {
        given.trim().to_string()
    } else if !from_json.is_empty() {
        from_json.to_string()
    } else if aborted {
        "aborted; the worker gave no reason".to_string()
    } else {
        String::new()
    };
    if reason.len() > 1024 {
        let field = if given.trim().is_empty() {
            "episode_json.abort_reason"
        } else {
            "abort_reason"
        };
        return Err(ApiError::invalid(field, "must be at most 1024 bytes"));
    }
    Ok(reason)
}

/// Checks an uploaded episode of `task` (`switchpush episode --json`
/// output) and makes its record: its index (required, except for a
/// live-episode task: 0 when absent), the trajectory (checked point by
/// point) and the rounds apart, the rest as metrics, and the abort reason
/// ([`stored_abort_reason`]). The store checks the index against the
/// task's episode count.
pub fn new_episode(task: &Task, up: &UploadEpisode) -> Result<NewEpisode, ApiError> {
    let index = match up.index {
        Some(i) => i,
        None if task.live_episode.is_some() => 0,
        None => {
            return Err(ApiError::invalid(
                "index",
                "required: the episode's index within its task (0 for the first), so that a re-leased task's \
                 episodes replace its earlier attempt's instead of adding to them",
            ));
        }
    };
    let value: serde_json::Value = serde_json::from_str(&up.episode_json)
        .map_err(|e| ApiError::invalid("episode_json", format!("not valid JSON: {e}")))?;
    let serde_json::Value::Object(mut map) = value else {
        return Err(ApiError::invalid("episode_json", "must be a JSON object"));
    };
    let success = map
        .get("success")
        .and_then(|v| v.as_bool())
        .ok_or_else(|| ApiError::invalid("episode_json.success", "required, a boolean"))?;
    let trajectory = match map.remove("trajectory") {
        None | Some(serde_json::Value::Null) => Vec::new(),
        Some(serde_json::Value::Array(points)) => points,
        Some(_) => return Err(ApiError::invalid("episode_json.trajectory", "must be an array")),
    };
    if trajectory.len() > MAX_TRAJECTORY_POINTS {
        return Err(ApiError::invalid(
            "episode_json.trajectory",
            format!(
                "{} points is more than the {MAX_TRAJECTORY_POINTS} allowed",
                trajectory.len()
            ),
        ));
    }
    let mut points = Vec::with_capacity(trajectory.len());
    for (i, p) in trajectory.into_iter().enumerate() {
        let p: UploadedPoint = serde_json::from_value(p).map_err(|e| {
            ApiError::invalid(
                format!("episode_json.trajectory[{i}]"),
                format!("expected {{\"t\", \"pose\": [x, y, theta], \"pusher\": [x, y], \"round\"}}: {e}"),
            )
        })?;
        if !(p.t.is_finite() && p.pose.iter().chain(&p.pusher).all(|v| v.is_finite())) {
            return Err(ApiError::invalid(
                format!("episode_json.trajectory[{i}]"),
                "values must be finite",
            ));
        }
        points.push(p);
    }
    let rounds = match map.remove("rounds") {
        None | Some(serde_json::Value::Null) => Vec::new(),
        Some(serde_json::Value::Array(r)) => r,
        Some(_) => return Err(ApiError::invalid("episode_json.rounds", "must be an array")),
    };
    let live_cell = task.live_episode.as_ref().map(|s| s.cell_id.as_str());
    let cell_id = if !up.live {
        if !up.cell_id.is_empty() {
            return Err(ApiError::invalid("cell_id", "only a live episode has a cell"));
        }
        String::new()
    } else if up.cell_id.is_empty() {
        live_cell.unwrap_or_default().to_string()
    } else if !valid_name(&up.cell_id) {
        return Err(ApiError::invalid(
            "cell_id",
            format!(
                "must be 1 to 64 characters of letters, digits, '-', '_' or '.', got {}",
                echo(&up.cell_id)
            ),
        ));
    } else if live_cell.is_some_and(|c| c != up.cell_id) {
        return Err(ApiError::invalid(
            "cell_id",
            format!(
                "task {} runs on cell {:?}, not {}",
                task.id,
                live_cell.unwrap_or_default(),
                echo(&up.cell_id)
            ),
        ));
    } else {
        up.cell_id.clone()
    };
    let abort_reason = stored_abort_reason(&up.abort_reason, &map)?;
    if !abort_reason.is_empty() && success {
        return Err(ApiError::invalid(
            "abort_reason",
            "an aborted episode cannot be a success (episode_json.success is true)",
        ));
    }
    let trajectory_points = points.len() as u32;
    let new = NewEpisode {
        index,
        live: up.live,
        cell_id,
        success,
        abort_reason,
        metrics_json: serde_json::Value::Object(map).to_string(),
        trajectory_json: serde_json::json!({ "trajectory": points, "rounds": rounds }).to_string(),
        trajectory_points,
    };
    Ok(new)
}
