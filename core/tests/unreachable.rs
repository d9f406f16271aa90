//! A plant that finds the chosen point out of reach when it comes to move
//! (live: the relocation, planned again on the settled pose, leaves the
//! workspace) says so with `PlantError::Unreachable` before anything moves.
//! The round is then unplayed (`unreachable`), the point is masked from
//! that state, and the episode goes on with another point; only when every
//! point is out of reach does it abort, saying so for each.

use nalgebra::{Point2, Vector2};
use switchpush_core::executor::{EpisodeEnd, ExecConfig, Executor, GreedySelector, RoundEnd};
use switchpush_core::plant::{Approach, Plant, PlantError, Settled};
use switchpush_core::sim::{Simulator, Workspace};
use switchpush_core::{Object, Pose};

/// The simulator, refusing its first `refuse` relocations.
struct Balky {
    sim: Simulator,
    refuse: usize,
    refused: usize,
}

impl Plant for Balky {
    fn measure(&mut self) -> Result<Pose, PlantError> {
        self.sim.measure()
    }
    fn truth(&self) -> Pose {
        Plant::truth(&self.sim)
    }
    fn pusher(&self) -> Point2<f64> {
        Plant::pusher(&self.sim)
    }
    fn pusher_radius(&self) -> f64 {
        Plant::pusher_radius(&self.sim)
    }
    fn relocate(&mut self, approach: &Approach) -> Result<(), PlantError> {
        if self.refused < self.refuse {
            self.refused += 1;
            return Err(PlantError::Unreachable("the test's plant refuses it".into()));
        }
        self.sim.relocate(approach)
    }
    fn push(&mut self, displacement: Vector2<f64>, speed: f64) -> Result<(), PlantError> {
        self.sim.push(displacement, speed)
    }
    fn out_of_workspace(&self) -> bool {
        Plant::out_of_workspace(&self.sim)
    }
    fn workspace(&self) -> Workspace {
        Plant::workspace(&self.sim)
    }
    fn settle(&mut self, retreat: Vector2<f64>, samples: usize) -> Result<Settled, PlantError> {
        self.sim.settle(retreat, samples)
    }
}

fn run(refuse: usize) -> switchpush_core::executor::Episode {
    let object = Object::builtin("T").unwrap();
    let config = ExecConfig::default();
    let exec = Executor::new(object.clone(), config).unwrap();
    let mut sim = Simulator::new(&object, config.sim, 3).unwrap();
    sim.reset(Pose::new(-0.1, 0.1, -2.356), Point2::new(1e3, 1e3)).unwrap();
    let plant = Balky {
        sim,
        refuse,
        refused: 0,
    };
    let mut run = exec.start_with(plant, Pose::new(0.0, 0.0, 0.0), false).unwrap();
    while run.end().is_none() {
        exec.decide_and_step(&mut run, &mut GreedySelector).unwrap();
    }
    exec.finish(run)
}

#[test]
fn a_point_out_of_reach_at_the_last_moment_is_skipped_not_an_abort() {
    let ep = run(2);
    assert_eq!(ep.end, EpisodeEnd::Success, "{:?}", ep.abort_reason);
    let (a, b, c) = (&ep.rounds[0], &ep.rounds[1], &ep.rounds[2]);
    assert_eq!((a.end, b.end), (RoundEnd::Unreachable, RoundEnd::Unreachable));
    assert_eq!((a.steps, b.steps, a.push_distance), (0, 0, 0.0), "nothing moved");
    // Each refused point is masked from that state: the next decision
    // picks another.
    assert!(
        a.point != b.point && c.point != a.point && c.point != b.point,
        "{:?}",
        ep.rounds
    );
    assert_ne!(c.end, RoundEnd::Unreachable);
}

#[test]
fn only_when_every_point_is_out_of_reach_does_the_episode_abort() {
    let ep = run(usize::MAX);
    assert_eq!(ep.end, EpisodeEnd::Aborted);
    let n = Object::builtin("T").unwrap().push_points().len();
    // One refused round per point, each point once, then the abort.
    assert_eq!(ep.rounds.len(), n, "{:?}", ep.rounds);
    assert!(ep.rounds.iter().all(|r| r.end == RoundEnd::Unreachable));
    let mut points: Vec<u32> = ep.rounds.iter().map(|r| r.point).collect();
    points.sort();
    points.dedup();
    assert_eq!(points.len(), n);
    let why = ep.abort_reason.unwrap_or_default();
    assert!(why.starts_with("no feasible push point: "), "{why}");
}
