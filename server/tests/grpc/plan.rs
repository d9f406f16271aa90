//! PlanService with the greedy selector: a push point and inputs, a fixed
//! point, bad requests, and at the goal.

use crate::clients;
use crate::common::*;
use switchpush_proto::v1 as pb;
use tonic::Code;

#[tokio::test]
async fn plan_greedy_returns_a_push_point_and_inputs() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let req = pb::PlanRequest {
        object: "T".into(),
        pose: Some(pb::Pose {
            x: 0.1,
            y: 0.1,
            theta: 0.0,
        }),
        goal: Some(pb::Pose::default()),
        ..Default::default()
    };
    let p = step("plan", c.plan.plan(req.clone())).await.unwrap().into_inner();
    assert!((1..=6).contains(&p.push_point), "{}", p.push_point);
    assert!(p.q_values.is_empty());
    assert_eq!(p.inputs.len(), 10);
    assert_eq!(p.predicted.len(), 11);
    assert!(!p.at_goal);
    assert!(p.inputs.iter().all(|u| u.x.abs() <= 0.0101 && u.y.abs() <= 0.0101));
    assert!(p.inputs.iter().any(|u| u.x.hypot(u.y) > 1e-4), "the MPC should push");
    let start = p.pusher_start.unwrap();
    assert!(start.x.is_finite() && start.y.is_finite());
    // A fixed point.
    let mut fixed = req.clone();
    fixed.push_point = 3;
    assert_eq!(
        step("plan", c.plan.plan(fixed)).await.unwrap().into_inner().push_point,
        3
    );
    let mut bad = req.clone();
    bad.push_point = 9;
    let e = step("plan", c.plan.plan(bad)).await.unwrap_err();
    assert!(e.message().starts_with("push_point:"), "{}", e.message());
    let mut bad = req.clone();
    bad.pose = None;
    let e = step("plan", c.plan.plan(bad)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(e.message(), "pose: required");
    let mut bad = req.clone();
    bad.object = "hexagon".into();
    assert_eq!(step("plan", c.plan.plan(bad)).await.unwrap_err().code(), Code::NotFound);
    let mut bad = req.clone();
    bad.model = "production".into();
    let e = step("plan", c.plan.plan(bad)).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().starts_with("model:"), "{}", e.message());
    // At the goal.
    let mut at = req;
    at.pose = Some(pb::Pose::default());
    assert!(step("plan", c.plan.plan(at)).await.unwrap().into_inner().at_goal);
    s.stop().await;
}
