//! The training run around [`Trainer`]: the epoch loop with its stopping
//! rule, then the final evaluation and the model file. `switchpush train`
//! and the service's worker both run it, each with its own [`LoopHooks`]
//! (a progress bar and a log file; checkpoint uploads and a cancel flag).

use super::{EpochMetrics, EvalRecord, LearnError, ModelFile, Trainer};

/// How long to train and how to evaluate at the end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopPlan {
    /// `Some(n)`: train until `n` epochs in total (a resumed run's earlier
    /// epochs count) without the held-out checks; `None`: until the
    /// targets are met, within the cap.
    pub epochs: Option<usize>,
    /// The cap when training to the targets; `None`: the trainer's
    /// `targets.max_epochs`. Ignored with `epochs`.
    pub max_epochs: Option<usize>,
    /// Episodes of the final evaluation (0: none).
    pub eval_episodes: usize,
    /// Seed of the final evaluation's starts.
    pub eval_seed: u64,
}

impl LoopPlan {
    /// The last epoch the loop may run to.
    pub fn cap(&self, trainer: &Trainer) -> usize {
        self.epochs
            .unwrap_or_else(|| self.max_epochs.unwrap_or(trainer.config().targets.max_epochs))
    }
}

/// What the caller does around the loop. Errors of the hooks stop the run
/// and are returned as they are.
pub trait LoopHooks {
    type Error: From<LearnError>;

    /// After every epoch, with the trainer at the epoch's end (ready to
    /// checkpoint) and the epoch's metrics.
    fn epoch_done(&mut self, trainer: &Trainer, metrics: &EpochMetrics) -> Result<(), Self::Error>;

    /// Asked before every epoch and before the final evaluation; `true`
    /// ends the run as [`LoopEnd::Cancelled`].
    fn cancelled(&mut self) -> bool {
        false
    }

    /// After the last epoch, before the final evaluation.
    fn epochs_finished(&mut self, _trainer: &Trainer) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// A finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopOutcome {
    /// The final evaluation (`None` with `eval_episodes` 0).
    pub final_eval: Option<EvalRecord>,
    /// The model file of the trained network, with the final evaluation.
    pub model: ModelFile,
    /// Trained to the targets (no fixed epoch count) and they were met.
    pub targets_met: bool,
    /// The cap stopped the run and the model is the network of this
    /// earlier epoch, the best on a held-out evaluation (`None`: the last
    /// epoch's).
    pub kept_epoch: Option<usize>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopEnd {
    Finished(Box<LoopOutcome>),
    /// [`LoopHooks::cancelled`] said so.
    Cancelled,
}

/// Trains while `trainer.epoch() < cap` and, without a fixed epoch count,
/// the targets are unmet (checking them after every epoch); then runs the
/// final evaluation and builds the model file.
pub fn train_loop<H: LoopHooks>(trainer: &mut Trainer, plan: &LoopPlan, hooks: &mut H) -> Result<LoopEnd, H::Error> {
    let fixed = plan.epochs.is_some();
    let cap = plan.cap(trainer);
    while trainer.epoch() < cap && (fixed || !trainer.targets_met()) {
        if hooks.cancelled() {
            return Ok(LoopEnd::Cancelled);
        }
        let m = match trainer.train_epoch(!fixed) {
            Err(LearnError::Cancelled) => return Ok(LoopEnd::Cancelled),
            m => m?,
        };
        hooks.epoch_done(trainer, &m)?;
    }
    if hooks.cancelled() {
        return Ok(LoopEnd::Cancelled);
    }
    hooks.epochs_finished(trainer)?;
    // A run to the targets that the cap stopped keeps its best network.
    let kept_epoch = if fixed || trainer.targets_met() {
        None
    } else {
        trainer.keep_best()
    };
    let final_eval = if plan.eval_episodes > 0 {
        match trainer.final_evaluation(plan.eval_episodes, plan.eval_seed) {
            Err(LearnError::Cancelled) => return Ok(LoopEnd::Cancelled),
            e => Some(e?),
        }
    } else {
        None
    };
    let model = trainer.model_file(final_eval)?;
    Ok(LoopEnd::Finished(Box::new(LoopOutcome {
        final_eval,
        model,
        targets_met: !fixed && trainer.targets_met(),
        kept_epoch,
    })))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Object;
    use crate::executor::ExecConfig;
    use crate::learn::{OptimizerKind, TrainConfig};

    fn small() -> Trainer {
        let mut c = TrainConfig {
            episodes_per_epoch: 1,
            warmup: 8,
            batch_size: 8,
            ..TrainConfig::default()
        };
        c.optimizer.kind = OptimizerKind::Adam;
        c.optimizer.learning_rate = 1e-3;
        c.net.hidden = vec![8, 8];
        Trainer::new(Object::builtin("T").unwrap(), ExecConfig::default(), c, 5).unwrap()
    }

    #[derive(Default)]
    struct Record {
        epochs: Vec<usize>,
        cancel_after: Option<usize>,
        finished: usize,
    }

    impl LoopHooks for Record {
        type Error = LearnError;
        fn epoch_done(&mut self, trainer: &Trainer, m: &EpochMetrics) -> Result<(), LearnError> {
            assert_eq!(trainer.epoch(), m.epoch);
            self.epochs.push(m.epoch);
            Ok(())
        }
        fn cancelled(&mut self) -> bool {
            self.cancel_after.is_some_and(|n| self.epochs.len() >= n)
        }
        fn epochs_finished(&mut self, _: &Trainer) -> Result<(), LearnError> {
            self.finished += 1;
            Ok(())
        }
    }

    #[test]
    fn fixed_epochs_match_the_hand_written_loop_and_evaluate_once() {
        let plan = LoopPlan {
            epochs: Some(2),
            max_epochs: None,
            eval_episodes: 2,
            eval_seed: 7,
        };
        let mut a = small();
        let mut hooks = Record::default();
        let LoopEnd::Finished(out) = train_loop(&mut a, &plan, &mut hooks).unwrap() else {
            panic!("not cancelled")
        };
        assert_eq!(hooks.epochs, [1, 2]);
        assert_eq!(hooks.finished, 1);
        assert!(!out.targets_met);
        // The same run by hand: the same weights and the same evaluation.
        let mut b = small();
        for _ in 0..2 {
            b.train_epoch(false).unwrap();
        }
        let eval = b.final_evaluation(2, 7).unwrap();
        assert_eq!(out.final_eval, Some(eval));
        let (fa, fb) = (out.model, b.model_file(Some(eval)).unwrap());
        assert_eq!(fa.weights_sha256, fb.weights_sha256);
        assert_eq!(fa.metrics.final_eval, Some(eval));
        assert_eq!(fa.metrics.epochs, 2);
    }

    #[test]
    fn cancel_stops_before_the_next_epoch_and_skips_the_evaluation() {
        let plan = LoopPlan {
            epochs: Some(5),
            max_epochs: None,
            eval_episodes: 2,
            eval_seed: 7,
        };
        let mut t = small();
        let mut hooks = Record {
            cancel_after: Some(1),
            ..Record::default()
        };
        assert_eq!(train_loop(&mut t, &plan, &mut hooks).unwrap(), LoopEnd::Cancelled);
        assert_eq!(hooks.epochs, [1]);
        assert_eq!(hooks.finished, 0);
        assert_eq!(t.epoch(), 1);
    }

    /// A cancel raised once the epochs are done (as a worker's cancel can
    /// arrive during the final evaluation) stops the evaluation at its
    /// next episode: the run ends cancelled, not with a model.
    #[test]
    fn a_cancel_during_the_final_evaluation_stops_it() {
        use std::sync::Arc;
        use std::sync::atomic::{AtomicBool, Ordering};
        struct CancelAtTheEnd(Arc<AtomicBool>);
        impl LoopHooks for CancelAtTheEnd {
            type Error = LearnError;
            fn epoch_done(&mut self, _: &Trainer, _: &EpochMetrics) -> Result<(), LearnError> {
                Ok(())
            }
            fn epochs_finished(&mut self, _: &Trainer) -> Result<(), LearnError> {
                self.0.store(true, Ordering::SeqCst);
                Ok(())
            }
        }
        let plan = LoopPlan {
            epochs: Some(1),
            max_epochs: None,
            eval_episodes: 50,
            eval_seed: 7,
        };
        let mut t = small();
        let flag = Arc::new(AtomicBool::new(false));
        t.set_cancel(flag.clone());
        let end = train_loop(&mut t, &plan, &mut CancelAtTheEnd(flag)).unwrap();
        assert_eq!(end, LoopEnd::Cancelled);
        // And during training: the next episode stops the epoch.
        let mut t = small();
        t.set_cancel(Arc::new(AtomicBool::new(true)));
        assert!(matches!(t.train_epoch(true), Err(LearnError::Cancelled)));
    }

    /// A run the cap stops keeps the network of its best held-out
    /// evaluation, not its last one.
    #[test]
    fn a_run_stopped_at_the_cap_keeps_its_best_network() {
        struct Weights(Vec<String>);
        impl LoopHooks for Weights {
            type Error = LearnError;
            fn epoch_done(&mut self, t: &Trainer, _: &EpochMetrics) -> Result<(), LearnError> {
                self.0
                    .push(super::super::model::sha256_hex(&t.online_weights()?.to_bytes()));
                Ok(())
            }
        }
        let mut t = small();
        // Every epoch is evaluated (a trigger of 0) and none can pass: two
        // decisions cannot bring the object within 2 mm and 0.5°, and the
        // screen must succeed every time. So the cap ends the run.
        let mut c = t.config().clone();
        c.targets.train_success = 0.0;
        c.targets.eval_success = 1.0;
        c.targets.stop_success = 1.0;
        c.targets.screen_episodes = 4;
        c.targets.eval_episodes = 4;
        let exec = ExecConfig {
            max_decisions: 2,
            goal_position: 0.002,
            goal_angle: 0.5f64.to_radians(),
            ..ExecConfig::default()
        };
        t = Trainer::new(Object::builtin("T").unwrap(), exec, c, 5).unwrap();
        let plan = LoopPlan {
            epochs: None,
            max_epochs: Some(4),
            eval_episodes: 0,
            eval_seed: 7,
        };
        let mut hooks = Weights(Vec::new());
        let LoopEnd::Finished(out) = train_loop(&mut t, &plan, &mut hooks).unwrap() else {
            panic!("not cancelled")
        };
        assert!(!out.targets_met);
        let p = t.progress();
        let best = p.best_epoch.expect("held-out evaluations ran");
        let rates: Vec<f64> = t
            .metrics()
            .iter()
            .flat_map(|m| m.screen.iter().chain(m.eval.iter()).map(|e| e.success_rate))
            .collect();
        assert!(!rates.is_empty());
        assert!(rates.iter().all(|&r| r <= p.best_success.unwrap()), "{rates:?} {p:?}");
        assert_eq!(out.kept_epoch, (best != 4).then_some(best));
        assert_eq!(
            out.model.weights_sha256,
            hooks.0[best - 1],
            "the model is epoch {best}'s network"
        );
        // Every screen scored 0: the first stays the best, and the model is
        // not the last epoch's network.
        assert_eq!((best, p.best_success), (1, Some(0.0)));
        assert_ne!(hooks.0[0], hooks.0[3]);
    }

    #[test]
    fn the_cap_stops_a_run_to_the_targets() {
        let plan = LoopPlan {
            epochs: None,
            max_epochs: Some(1),
            eval_episodes: 0,
            eval_seed: 7,
        };
        let mut t = small();
        assert_eq!(plan.cap(&t), 1);
        let mut hooks = Record::default();
        let LoopEnd::Finished(out) = train_loop(&mut t, &plan, &mut hooks).unwrap() else {
            panic!("not cancelled")
        };
        assert_eq!(hooks.epochs, [1]);
        assert_eq!(out.final_eval, None);
        assert!(!out.targets_met);
        let default_cap = LoopPlan {
            max_epochs: None,
            ..plan
        };
        assert_eq!(default_cap.cap(&t), t.config().targets.max_epochs);
    }
}
