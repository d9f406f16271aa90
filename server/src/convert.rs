//! Conversions between the service's types ([`crate::types`]) and the prost
//! messages of `switchpush.v1`, and between objects in the store
//! (`switchpush_core::ObjectSpec`) and `ObjectVersion`.

use crate::error::ApiError;
use crate::store::StoredObject;
use crate::types as t;
use switchpush_core::Object;
use switchpush_core::object::PushPointsSpec;
use switchpush_proto::v1 as pb;

pub fn vec2(v: t::Vec2) -> pb::Vec2 {
    pb::Vec2 { x: v.x, y: v.y }
}

pub fn vec2_in(v: &pb::Vec2) -> t::Vec2 {
    t::Vec2 { x: v.x, y: v.y }
}

pub fn pose(p: t::Pose) -> pb::Pose {
    pb::Pose {
        x: p.x,
        y: p.y,
        theta: p.theta,
    }
}

pub fn pose_in(p: &pb::Pose) -> t::Pose {
    t::Pose {
        x: p.x,
        y: p.y,
        theta: p.theta,
    }
}

pub fn method(m: t::Method) -> i32 {
    match m {
        t::Method::Unspecified => pb::Method::Unspecified as i32,
        t::Method::SpMpc => pb::Method::SpMpc as i32,
        t::Method::SpPp => pb::Method::SpPp as i32,
        t::Method::DdpgHer => pb::Method::DdpgHer as i32,
    }
}

pub fn method_in(field: &str, v: i32) -> Result<t::Method, ApiError> {
    match pb::Method::try_from(v) {
        Ok(pb::Method::Unspecified) => Ok(t::Method::Unspecified),
        Ok(pb::Method::SpMpc) => Ok(t::Method::SpMpc),
        Ok(pb::Method::SpPp) => Ok(t::Method::SpPp),
        Ok(pb::Method::DdpgHer) => Ok(t::Method::DdpgHer),
        Err(_) => Err(ApiError::invalid(field, format!("unknown method value {v}"))),
    }
}

pub fn kind(k: t::TaskKind) -> i32 {
    match k {
        t::TaskKind::Unspecified => pb::TaskKind::Unspecified as i32,
        t::TaskKind::Train => pb::TaskKind::Train as i32,
        t::TaskKind::Evaluate => pb::TaskKind::Evaluate as i32,
        t::TaskKind::LiveEpisode => pb::TaskKind::LiveEpisode as i32,
    }
}

pub fn kind_in(field: &str, v: i32) -> Result<t::TaskKind, ApiError> {
    match pb::TaskKind::try_from(v) {
        Ok(pb::TaskKind::Unspecified) => Ok(t::TaskKind::Unspecified),
        Ok(pb::TaskKind::Train) => Ok(t::TaskKind::Train),
        Ok(pb::TaskKind::Evaluate) => Ok(t::TaskKind::Evaluate),
        Ok(pb::TaskKind::LiveEpisode) => Ok(t::TaskKind::LiveEpisode),
        Err(_) => Err(ApiError::invalid(field, format!("unknown task kind value {v}"))),
    }
}

pub fn state(s: t::TaskState) -> i32 {
    match s {
        t::TaskState::Unspecified => pb::TaskState::Unspecified as i32,
        t::TaskState::Queued => pb::TaskState::Queued as i32,
        t::TaskState::Leased => pb::TaskState::Leased as i32,
        t::TaskState::Running => pb::TaskState::Running as i32,
        t::TaskState::Succeeded => pb::TaskState::Succeeded as i32,
        t::TaskState::Failed => pb::TaskState::Failed as i32,
        t::TaskState::Cancelled => pb::TaskState::Cancelled as i32,
    }
}

pub fn state_in(field: &str, v: i32) -> Result<t::TaskState, ApiError> {
    Ok(match pb::TaskState::try_from(v) {
        Ok(pb::TaskState::Unspecified) => t::TaskState::Unspecified,
        Ok(pb::TaskState::Queued) => t::TaskState::Queued,
        Ok(pb::TaskState::Leased) => t::TaskState::Leased,
        Ok(pb::TaskState::Running) => t::TaskState::Running,
        Ok(pb::TaskState::Succeeded) => t::TaskState::Succeeded,
        Ok(pb::TaskState::Failed) => t::TaskState::Failed,
        Ok(pb::TaskState::Cancelled) => t::TaskState::Cancelled,
        Err(_) => return Err(ApiError::invalid(field, format!("unknown task state value {v}"))),
    })
}

// ----- objects -----

pub fn register_in(r: &pb::RegisterObjectRequest) -> t::RegisterObject {
    t::RegisterObject {
        name: r.name.clone(),
        polygon: r.polygon.iter().map(vec2_in).collect(),
        com: r.com.as_ref().map(vec2_in),
        h: r.h,
        pusher_radius: r.pusher_radius,
        push_points: r.push_points.iter().map(vec2_in).collect(),
        generate_push_points: r.generate_push_points,
    }
}

/// The core spec of a registration request.
pub fn register_spec(r: &t::RegisterObject) -> switchpush_core::ObjectSpec {
    let push_points = if r.push_points.is_empty() {
        Some(PushPointsSpec::Generate {
            count: if r.generate_push_points == 0 {
                switchpush_core::object::DEFAULT_PUSH_POINT_COUNT
            } else {
                r.generate_push_points as usize
            },
        })
    } else {
        Some(PushPointsSpec::Given(
            r.push_points.iter().map(|p| [p.x, p.y]).collect(),
        ))
    };
    switchpush_core::ObjectSpec {
        name: r.name.clone(),
        polygon: r.polygon.iter().map(|p| [p.x, p.y]).collect(),
        com: r.com.map(|c| [c.x, c.y]),
        h: r.h,
        pusher_radius: r.pusher_radius,
        push_points,
    }
}

/// The `ObjectVersion` of a stored object and the core object built from it.
pub fn object_version(s: &StoredObject, o: &Object) -> t::ObjectVersion {
    t::ObjectVersion {
        name: s.name.clone(),
        version: s.version,
        polygon: o
            .polygon()
            .vertices()
            .iter()
            .map(|p| t::Vec2 { x: p.x, y: p.y })
            .collect(),
        com: t::Vec2 {
            x: o.com().x,
            y: o.com().y,
        },
        h: o.limit_surface().h,
        h_derived: o.h_derived(),
        pusher_radius: o.pusher_radius(),
        push_points: o
            .push_points()
            .iter()
            .map(|p| t::PushPoint {
                id: p.id,
                position: t::Vec2 {
                    x: p.position.x,
                    y: p.position.y,
                },
                normal: t::Vec2 {
                    x: p.normal.x,
                    y: p.normal.y,
                },
            })
            .collect(),
        area: o.polygon().area(),
        builtin: s.builtin,
        created_unix_ms: s.created_unix_ms,
    }
}

pub fn object_out(o: &t::ObjectVersion) -> pb::ObjectVersion {
    pb::ObjectVersion {
        name: o.name.clone(),
        version: o.version,
        polygon: o.polygon.iter().copied().map(vec2).collect(),
        com: Some(vec2(o.com)),
        h: o.h,
        h_derived: o.h_derived,
        pusher_radius: o.pusher_radius,
        push_points: o
            .push_points
            .iter()
            .map(|p| pb::PushPoint {
                id: p.id,
                position: Some(vec2(p.position)),
                normal: Some(vec2(p.normal)),
            })
            .collect(),
        area: o.area,
        builtin: o.builtin,
        created_unix_ms: o.created_unix_ms,
    }
}

// ----- tasks -----

pub fn train(s: &t::TrainSpec) -> pb::TrainSpec {
    pb::TrainSpec {
        object: s.object.clone(),
        object_version: s.object_version,
        method: method(s.method),
        seed: s.seed,
        epochs: s.epochs,
        config_json: s.config_json.clone(),
        parent_model: s.parent_model.clone(),
        config: s.config.as_deref().map(train_config),
    }
}

/// A typed training configuration in the other of its two forms (the
/// proto's `pb::TrainConfig`, the REST types' `t::TrainConfig`): the same
/// fields under the same names in module `$m`; `$pose` maps a pose, `$kind`
/// an optimizer kind.
macro_rules! train_config_in_module {
    ($c:expr, $m:ident, $pose:expr, $kind:expr) => {
        $m::TrainConfig {
            net: $c.net.as_ref().map(|n| $m::NetConfig {
                hidden: n.hidden.clone(),
            }),
            optimizer: $c.optimizer.as_ref().map(|o| $m::OptimizerConfig {
                kind: $kind(o.kind),
                learning_rate: o.learning_rate,
                momentum: o.momentum,
                dampening: o.dampening,
                weight_decay: o.weight_decay,
                adam_beta1: o.adam_beta1,
                adam_beta2: o.adam_beta2,
                adam_epsilon: o.adam_epsilon,
            }),
            gamma: $c.gamma,
            alpha: $c.alpha,
            epsilon_start: $c.epsilon_start,
            epsilon_end: $c.epsilon_end,
            epsilon_decay_epochs: $c.epsilon_decay_epochs,
            episodes_per_epoch: $c.episodes_per_epoch,
            replay_capacity: $c.replay_capacity,
            batch_size: $c.batch_size,
            warmup: $c.warmup,
            updates_per_step: $c.updates_per_step,
            target_update: $c.target_update,
            double_q: $c.double_q,
            huber_delta: $c.huber_delta,
            goal: $c.goal.as_ref().map($pose),
            start_margin: $c.start_margin,
            state_scale: $c.state_scale.as_ref().map($pose),
            targets: $c.targets.as_ref().map(|x| $m::TrainTargets {
                train_success: x.train_success,
                eval_success: x.eval_success,
                stop_success: x.stop_success,
                screen_episodes: x.screen_episodes,
                eval_episodes: x.eval_episodes,
                max_epochs: x.max_epochs,
                eval_seed_offset: x.eval_seed_offset,
                confirm_episodes: x.confirm_episodes,
            }),
            eval_episodes: $c.eval_episodes,
            eval_seed: $c.eval_seed,
            preset: $c.preset.clone(),
        }
    };
}

pub fn train_config(c: &t::TrainConfig) -> pb::TrainConfig {
    let kind = |k: t::Optimizer| {
        (match k {
            t::Optimizer::Unspecified => pb::Optimizer::Unspecified,
            t::Optimizer::Sgd => pb::Optimizer::Sgd,
            t::Optimizer::Adam => pb::Optimizer::Adam,
        }) as i32
    };
    train_config_in_module!(c, pb, |p: &t::Pose| pose(*p), kind)
}

/// A typed training configuration from the wire; an unknown optimizer is
/// an error of `train.config.optimizer.kind`.
pub fn train_config_in(c: &pb::TrainConfig) -> Result<t::TrainConfig, ApiError> {
    if let Some(o) = &c.optimizer
        && pb::Optimizer::try_from(o.kind).is_err()
    {
        return Err(ApiError::invalid(
            "train.config.optimizer.kind",
            format!("unknown optimizer {}", o.kind),
        ));
    }
    let kind = |k: i32| match pb::Optimizer::try_from(k) {
        Ok(pb::Optimizer::Sgd) => t::Optimizer::Sgd,
        Ok(pb::Optimizer::Adam) => t::Optimizer::Adam,
        _ => t::Optimizer::Unspecified,
    };
    Ok(train_config_in_module!(c, t, pose_in, kind))
}

pub fn train_in(s: &pb::TrainSpec) -> Result<t::TrainSpec, ApiError> {
    Ok(t::TrainSpec {
        object: s.object.clone(),
        object_version: s.object_version,
        method: method_in("train.method", s.method)?,
        seed: s.seed,
        epochs: s.epochs,
        config_json: s.config_json.clone(),
        parent_model: s.parent_model.clone(),
        config: s.config.as_ref().map(train_config_in).transpose()?.map(Box::new),
    })
}

pub fn evaluate(s: &t::EvaluateSpec) -> pb::EvaluateSpec {
    pb::EvaluateSpec {
        object: s.object.clone(),
        object_version: s.object_version,
        model: s.model.clone(),
        selector: s.selector.clone(),
        method: method(s.method),
        episodes: s.episodes,
        seed: s.seed,
        goal_position_tolerance: s.goal_position_tolerance,
        goal_angle_tolerance: s.goal_angle_tolerance,
    }
}

pub fn evaluate_in(s: &pb::EvaluateSpec) -> Result<t::EvaluateSpec, ApiError> {
    Ok(t::EvaluateSpec {
        object: s.object.clone(),
        object_version: s.object_version,
        model: s.model.clone(),
        selector: s.selector.clone(),
        method: method_in("evaluate.method", s.method)?,
        episodes: s.episodes,
        seed: s.seed,
        goal_position_tolerance: s.goal_position_tolerance,
        goal_angle_tolerance: s.goal_angle_tolerance,
    })
}

pub fn live(s: &t::LiveEpisodeSpec) -> pb::LiveEpisodeSpec {
    pb::LiveEpisodeSpec {
        cell_id: s.cell_id.clone(),
        object: s.object.clone(),
        object_version: s.object_version,
        goal: s.goal.map(pose),
        model: s.model.clone(),
        goal_position_tolerance: s.goal_position_tolerance,
        goal_angle_tolerance: s.goal_angle_tolerance,
    }
}

pub fn live_in(s: &pb::LiveEpisodeSpec) -> t::LiveEpisodeSpec {
    t::LiveEpisodeSpec {
        cell_id: s.cell_id.clone(),
        object: s.object.clone(),
        object_version: s.object_version,
        goal: s.goal.as_ref().map(pose_in),
        model: s.model.clone(),
        goal_position_tolerance: s.goal_position_tolerance,
        goal_angle_tolerance: s.goal_angle_tolerance,
    }
}

pub fn submit_in(r: &pb::SubmitTaskRequest) -> Result<t::SubmitTask, ApiError> {
    use pb::submit_task_request::Spec;
    let mut out = t::SubmitTask {
        idempotency_key: r.idempotency_key.clone(),
        ..Default::default()
    };
    match &r.spec {
        Some(Spec::Train(s)) => out.train = Some(train_in(s)?),
        Some(Spec::Evaluate(s)) => out.evaluate = Some(evaluate_in(s)?),
        Some(Spec::LiveEpisode(s)) => out.live_episode = Some(live_in(s)),
        None => {}
    }
    Ok(out)
}

pub fn task(x: &t::Task) -> pb::Task {
    use pb::task::Spec;
    let spec = if let Some(s) = &x.train {
        Some(Spec::Train(train(s)))
    } else if let Some(s) = &x.evaluate {
        Some(Spec::Evaluate(evaluate(s)))
    } else {
        x.live_episode.as_ref().map(|s| Spec::LiveEpisode(live(s)))
    };
    pb::Task {
        id: x.id.clone(),
        kind: kind(x.kind),
        state: state(x.state),
        spec,
        attempts: x.attempts,
        worker_id: x.worker_id.clone(),
        error: x.error.clone(),
        cancel_requested: x.cancel_requested,
        model_version: x.model_version.clone(),
        result_json: x.result_json.clone(),
        created_unix_ms: x.created_unix_ms,
        updated_unix_ms: x.updated_unix_ms,
        last_failure: x.last_failure.clone(),
    }
}

pub fn epoch(e: &t::EpochMetrics) -> pb::EpochMetrics {
    pb::EpochMetrics {
        epoch: e.epoch,
        success_rate: e.success_rate,
        epsilon: e.epsilon,
        loss: e.loss,
        wall_time_s: e.wall_time_s,
    }
}

pub fn episode(e: &t::EpisodeResult) -> pb::EpisodeResult {
    pb::EpisodeResult {
        episode_id: e.episode_id.clone(),
        success: e.success,
        decisions: e.decisions,
        path_length: e.path_length,
        angle_path: e.angle_path,
        sim_time_s: e.sim_time_s,
        live: e.live,
        index: e.index,
    }
}

pub fn event(e: &t::TaskEvent) -> pb::TaskEvent {
    use pb::task_event::Event;
    let event = match &e.event {
        t::EventBody::State(s) => Event::State(state(*s)),
        t::EventBody::Epoch(m) => Event::Epoch(epoch(m)),
        t::EventBody::Episode(r) => Event::Episode(episode(r)),
        t::EventBody::ProgressJson(j) => Event::ProgressJson(j.clone()),
    };
    pb::TaskEvent {
        task_id: e.task_id.clone(),
        seq: e.seq,
        unix_ms: e.unix_ms,
        attempt: e.attempt,
        event: Some(event),
    }
}

/// A worker's epoch metrics.
pub fn epoch_in(m: &pb::EpochMetrics) -> t::EpochMetrics {
    t::EpochMetrics {
        epoch: m.epoch,
        success_rate: m.success_rate,
        epsilon: m.epsilon,
        loss: m.loss,
        wall_time_s: m.wall_time_s,
    }
}

/// A worker's event body (its `task_id`, `seq`, `unix_ms` and `attempt`
/// are assigned by the server).
pub fn event_body_in(i: usize, e: &pb::TaskEvent) -> Result<t::EventBody, ApiError> {
    use pb::task_event::Event;
    let field = format!("events[{i}]");
    Ok(match &e.event {
        Some(Event::State(s)) => t::EventBody::State(state_in(&format!("{field}.state"), *s)?),
        Some(Event::Epoch(m)) => t::EventBody::Epoch(epoch_in(m)),
        Some(Event::Episode(r)) => t::EventBody::Episode(t::EpisodeResult {
            episode_id: r.episode_id.clone(),
            success: r.success,
            decisions: r.decisions,
            path_length: r.path_length,
            angle_path: r.angle_path,
            sim_time_s: r.sim_time_s,
            live: r.live,
            // The server's, from the stored episode.
            index: None,
        }),
        Some(Event::ProgressJson(j)) => t::EventBody::ProgressJson(j.clone()),
        None => {
            return Err(ApiError::invalid(
                field,
                "event is empty; set state, epoch, episode or progress_json",
            ));
        }
    })
}

// ----- models -----

pub fn model(m: &t::ModelVersion) -> pb::ModelVersion {
    pb::ModelVersion {
        id: m.id.clone(),
        object: m.object.clone(),
        object_version: m.object_version,
        method: method(m.method),
        seed: m.seed,
        hyperparameters_json: m.hyperparameters_json.clone(),
        metrics_json: m.metrics_json.clone(),
        parent_id: m.parent_id.clone(),
        sha256: m.sha256.clone(),
        size_bytes: m.size_bytes,
        aliases: m.aliases.clone(),
        task_id: m.task_id.clone(),
        created_unix_ms: m.created_unix_ms,
    }
}

// ----- plan -----

pub fn plan_in(r: &pb::PlanRequest) -> t::PlanRequest {
    t::PlanRequest {
        object: r.object.clone(),
        object_version: r.object_version,
        pose: r.pose.as_ref().map(pose_in),
        goal: r.goal.as_ref().map(pose_in),
        model: r.model.clone(),
        push_point: r.push_point,
    }
}

pub fn plan(r: &t::PlanResponse) -> pb::PlanResponse {
    pb::PlanResponse {
        push_point: r.push_point,
        q_values: r.q_values.clone(),
        inputs: r.inputs.iter().copied().map(vec2).collect(),
        predicted: r.predicted.iter().copied().map(pose).collect(),
        at_goal: r.at_goal,
        solve_us: r.solve_us,
        pusher_start: Some(vec2(r.pusher_start)),
    }
}

// ----- episodes and workers -----

pub fn episode_record(e: &t::Episode) -> pb::Episode {
    pb::Episode {
        id: e.id.clone(),
        task_id: e.task_id.clone(),
        object: e.object.clone(),
        object_version: e.object_version,
        live: e.live,
        cell_id: e.cell_id.clone(),
        success: e.success,
        abort_reason: e.abort_reason.clone(),
        metrics_json: e.metrics_json.clone(),
        rounds_json: e.rounds_json.clone(),
        trajectory_points: e.trajectory_points,
        trajectory: e
            .trajectory
            .iter()
            .map(|p| pb::TrajectoryPoint {
                t: p.t,
                pose: Some(pose(p.pose)),
                pusher: Some(vec2(p.pusher)),
                round: p.round,
            })
            .collect(),
        created_unix_ms: e.created_unix_ms,
        attempt: e.attempt,
        index: e.index,
    }
}

pub fn worker_info(w: &t::WorkerInfo) -> pb::WorkerInfo {
    pb::WorkerInfo {
        id: w.id.clone(),
        first_seen_unix_ms: w.first_seen_unix_ms,
        last_seen_unix_ms: w.last_seen_unix_ms,
        active_tasks: w.active_tasks.clone(),
    }
}
