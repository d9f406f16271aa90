//! Physics cost per step and many cells in one process.
//!
//! `cargo run --release -p switchpush-gateway-sim --example bench_cells -- [CELLS] [SECONDS]`

use prost::Message;
use std::time::{Duration, Instant};
use switchpush_cell::ZenohOptions;
use switchpush_cell::msg::{CommandMode, PusherCommand};
use switchpush_core::Object;
use switchpush_gateway_sim::{PhysicsConfig, SimCell, SimCellConfig, World};
use zenoh::Wait;

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let args: Vec<String> = std::env::args().collect();
    let cells: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(20);
    let seconds: f64 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(5.0);

    // 1. One world stepped flat out: at rest, and while pushing.
    let cfg = PhysicsConfig::default();
    for o in Object::builtins() {
        let mut w = World::new(&o, &cfg, [0.0; 3], [-0.28, -0.28], false)?;
        let t = Instant::now();
        for _ in 0..4800 {
            w.step();
        }
        let rest = t.elapsed() / 4800;
        let (lo, _) = o.polygon().bounds();
        let y0 = lo.y - cfg.pusher_radius - 0.002;
        w.reset(w.object_pose(), [o.com().x, y0, cfg.lowered_z()]);
        let t = Instant::now();
        let mut n = 0u32;
        while !w.drive([o.com().x, y0 + 0.1, cfg.lowered_z()], 0.05) {
            n += 1;
        }
        println!(
            "{:>9}: step at rest {rest:?}, pushing {:?} ({} parts)",
            o.name(),
            t.elapsed() / n,
            w.parts().len()
        );
    }

    // 2. Many real-time cells on one session, each pushed back and forth.
    let session = zenoh::open(ZenohOptions::default().to_config()?).wait()?;
    let t_obj = Object::builtin("T")?;
    let (lo, _) = t_obj.polygon().bounds();
    let y0 = lo.y - cfg.pusher_radius - 0.002;
    let handles: Vec<_> = (0..cells)
        .map(|i| {
            let mut c = SimCellConfig::new(&format!("bench{i}"), t_obj.clone(), [0.0, 0.0, 0.0]);
            c.pusher_start = Some([t_obj.com().x, y0]);
            SimCell::start(c, session.clone())
        })
        .collect::<Result<_, _>>()?;
    let start = Instant::now();
    let mut seq = 0;
    while start.elapsed().as_secs_f64() < seconds {
        seq += 1;
        let phase = (start.elapsed().as_secs_f64() / 1.0) as u64 % 2;
        let y = if phase == 0 { y0 + 0.03 } else { y0 };
        for h in &handles {
            let cmd = PusherCommand {
                seq,
                mode: CommandMode::PushStep as i32,
                x: t_obj.com().x,
                y,
                speed: 0.05,
                controller: "bench".into(),
                stamp: 0.0,
            };
            session.put(h.keys().command.clone(), cmd.encode_to_vec()).wait()?;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let wall = start.elapsed().as_secs_f64();
    let snaps: Vec<_> = handles.iter().map(|h| h.snapshot()).collect();
    let step_us = snaps.iter().map(|s| s.mean_step_us).sum::<f64>() / cells as f64;
    let overruns: u64 = snaps.iter().map(|s| s.overruns).sum();
    let lag = snaps.iter().map(|s| wall - s.time).fold(0.0, f64::max);
    let mocap_hz = snaps.iter().map(|s| s.mocap_measured as f64 / s.time).sum::<f64>() / cells as f64;
    println!(
        "{cells} cells for {wall:.1} s: mean step {step_us:.1} µs, mocap {mocap_hz:.1} Hz, worst sim lag {lag:.3} s, overruns {overruns}"
    );
    for h in handles {
        h.stop()?;
    }
    Ok(())
}
