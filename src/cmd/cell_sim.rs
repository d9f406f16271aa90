//! `switchpush cell-sim`: a simulated lab cell on zenoh (rapier3d physics),
//! until Ctrl-C.

use crate::args;
use anyhow::{Context, Result, bail};
use clap::Args;
use switchpush_cell::ZenohOptions;
use switchpush_cell::msg::Workspace;
use switchpush_core::Pose;
use switchpush_gateway_sim::{
    FrictionField, MocapConfig, PhysicsConfig, PressureGradient, PusherDrive, SimCell, SimCellConfig, Variation,
};

#[derive(Args)]
pub struct CellSimArgs {
    /// The cell id: the {cell_id} of its key expressions switchpush/cells/{cell_id}/….
    #[arg(long, default_value = "lab1")]
    cell: String,
    /// A built-in object by name, or a custom object JSON file.
    #[arg(long, default_value = "T")]
    object: String,
    /// Where the object starts, at rest: X,Y,THETA of {B} in {W} (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", value_parser = args::pose, allow_hyphen_values = true)]
    from: Pose,
    /// A pusher that cannot lift (can_lift = false: LIFT and LOWER are rejected).
    #[arg(long)]
    planar: bool,
    /// Where the pusher centre starts: X,Y (default: the workspace corner farthest from the object).
    #[arg(long, value_name = "X,Y", value_parser = args::vec2, allow_hyphen_values = true)]
    pusher: Option<[f64; 2]>,
    /// Start with the pusher lifted.
    #[arg(long)]
    lifted: bool,
    /// zenoh endpoint to listen on (repeatable). Default tcp/127.0.0.1:7447
    /// (tls/127.0.0.1:7447 with --zenoh-tls-*), unless --zenoh-connect is
    /// given or the --zenoh-config file names endpoints.
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
    zenoh_listen: Vec<String>,
    /// zenoh endpoint to connect to, e.g. a router (repeatable).
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
    zenoh_connect: Vec<String>,
    /// Discover peers by UDP multicast (off by default).
    #[arg(long)]
    multicast_scouting: bool,
    #[command(flatten)]
    zenoh_security: super::live::ZenohSecurityArgs,
    /// Exclusive control (cell protocol revision 3): a claim lasts this
    /// long unless its controller renews it (s); 0: no claims (a revision
    /// 2 cell, every controller's commands accepted).
    #[arg(long = "claim-ttl", default_value = "2", value_parser = args::finite)]
    claim_ttl: f64,
    /// The workspace: XMIN,XMAX,YMIN,YMAX (m).
    #[arg(long, value_name = "XMIN,XMAX,YMIN,YMAX", value_parser = workspace, allow_hyphen_values = true,
          default_value = "-0.3,0.3,-0.3,0.3")]
    workspace: Workspace,
    /// Fastest pusher speed (m/s).
    #[arg(long = "max-speed", default_value = "0.1", value_parser = args::finite)]
    max_speed: f64,
    /// Halt when no command arrives for this long while moving (s).
    #[arg(long = "command-timeout", default_value = "0.3", value_parser = args::finite)]
    command_timeout: f64,
    /// Heartbeat period (s).
    #[arg(long = "heartbeat-period", default_value = "0.02", value_parser = args::finite)]
    heartbeat_period: f64,
    /// Mocap rate (Hz).
    #[arg(long = "mocap-rate", default_value = "120", value_parser = args::finite)]
    mocap_rate: f64,
    /// Standard deviation of the mocap noise on x and y (m).
    #[arg(long = "mocap-noise-xy", default_value = "0", value_parser = args::finite)]
    mocap_noise_xy: f64,
    /// Standard deviation of the mocap noise on θ (rad).
    #[arg(long = "mocap-noise-theta", default_value = "0", value_parser = args::finite)]
    mocap_noise_theta: f64,
    /// Mocap latency: delay between a measurement and its publication (s).
    #[arg(long = "mocap-latency", default_value = "0", value_parser = args::finite)]
    mocap_latency: f64,
    /// Probability that a mocap sample is dropped.
    #[arg(long = "mocap-drop", default_value = "0", value_parser = args::finite)]
    mocap_drop: f64,
    /// Seed of the mocap noise and dropouts.
    #[arg(long, default_value = "0")]
    seed: u64,
    /// Object mass (kg).
    #[arg(long, default_value = "0.2", value_parser = args::finite)]
    mass: f64,
    /// Object–table friction.
    #[arg(long = "mu-table", default_value = "0.3", value_parser = args::finite)]
    mu_table: f64,
    /// Pusher–object friction μ_c (Table 3: 0.6).
    #[arg(long = "mu-c", default_value = "0.6", value_parser = args::finite)]
    mu_c: f64,
    /// Object height (m).
    #[arg(long, default_value = "0.03", value_parser = args::finite)]
    height: f64,
    /// Pusher radius (m), published as the description's pusher_radius.
    #[arg(long = "pusher-radius", default_value = "0.012", value_parser = args::finite)]
    pusher_radius: f64,
    /// Physics steps per second.
    #[arg(long = "physics-hz", default_value = "480", value_parser = args::finite)]
    physics_hz: f64,
    /// The physics variations (boxed: they would make every command's
    /// arguments larger).
    #[command(flatten)]
    var: Box<VariationArgs>,
}

/// Physics that differ from the training simulator.
#[derive(Args)]
struct VariationArgs {
    /// Extra mocap delay per sample, uniform in [0, S] (s); samples keep their order.
    #[arg(long = "mocap-jitter", value_name = "S", default_value = "0", value_parser = args::finite)]
    mocap_jitter: f64,
    /// A PD-driven pusher that lags its reference: ẍ = KP (r − x) − KV ẋ in the
    /// plane (lag KV/KP · v at speed v); motions complete on the actual pusher.
    #[arg(long = "pusher-pd", value_name = "KP,KV", value_parser = args::vec2)]
    pusher_pd: Option<[f64; 2]>,
    /// Move the object's centre of mass from the registered one by DX,DY in {B} (m).
    #[arg(long = "com-offset", value_name = "DX,DY", value_parser = args::vec2, allow_hyphen_values = true)]
    com_offset: Option<[f64; 2]>,
    /// A gradient of the friction-weighted support pressure: towards DIR (rad, in {B}),
    /// relative change STRENGTH in [0, 1] from the CoM to the footprint's farthest point.
    #[arg(long, value_name = "DIR,STRENGTH", value_parser = args::vec2, allow_hyphen_values = true)]
    pressure: Option<[f64; 2]>,
    /// Table friction varying over {W}: μ_table·(1 + AMP·sin(2π k·p/WAVELENGTH + PHASE)),
    /// k the unit vector at angle DIR (rad).
    #[arg(long = "table-friction-field", value_name = "AMP,WAVELENGTH,DIR,PHASE", value_parser = four,
          allow_hyphen_values = true)]
    table_friction_field: Option<[f64; 4]>,
    /// Side of the grid of supports the footprint is split into for --pressure and
    /// --table-friction-field (m).
    #[arg(long = "support-cell", value_name = "M", default_value = "0.02", value_parser = args::finite)]
    support_cell: f64,
    /// A frictionless pusher (μ_c = 0; overrides --mu-c and --randomize).
    #[arg(long)]
    frictionless: bool,
    /// Draw μ_table, μ_c, the physics variations and the mocap's noise, latency, jitter
    /// and drops from SEED (as live-eval --randomize does), replacing --mu-table, --mu-c
    /// and --mocap-noise-*/--mocap-latency/--mocap-jitter/--mocap-drop; --pusher-pd,
    /// --com-offset, --pressure, --table-friction-field and --frictionless apply on top.
    #[arg(long, value_name = "SEED")]
    randomize: Option<u64>,
}

fn four(s: &str) -> Result<[f64; 4], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|_| format!("{p:?} is not a number")))
        .collect::<Result<_, _>>()?;
    let [a, b, c, d] = v[..] else {
        return Err(format!(
            "expected AMP,WAVELENGTH,DIR,PHASE (4 numbers), got {}",
            v.len()
        ));
    };
    if !v.iter().all(|x| x.is_finite()) {
        return Err("expected finite numbers".into());
    }
    Ok([a, b, c, d])
}

fn workspace(s: &str) -> Result<Workspace, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|_| format!("{p:?} is not a number")))
        .collect::<Result<_, _>>()?;
    let [x_min, x_max, y_min, y_max] = v[..] else {
        return Err(format!("expected XMIN,XMAX,YMIN,YMAX (4 numbers), got {}", v.len()));
    };
    if !v.iter().all(|x| x.is_finite()) || x_min >= x_max || y_min >= y_max {
        return Err("expected finite numbers with XMIN < XMAX and YMIN < YMAX".into());
    }
    Ok(Workspace {
        x_min,
        x_max,
        y_min,
        y_max,
    })
}

fn init_logs() {
    super::serve::init_tracing_or("warn,switchpush_gateway_sim=info");
}

pub fn run(a: CellSimArgs) -> Result<()> {
    init_logs();
    let object = args::load_object(&a.object)?;
    if a.physics_hz <= 0.0 {
        bail!("--physics-hz: must be > 0, got {}", a.physics_hz);
    }
    let mut config = SimCellConfig::new(&a.cell, object, a.from.as_array());
    config.can_lift = !a.planar;
    config.pusher_start = a.pusher;
    config.pusher_lifted = a.lifted;
    config.workspace = a.workspace;
    config.max_speed = a.max_speed;
    config.command_timeout_s = a.command_timeout;
    config.claim_ttl_s = a.claim_ttl;
    config.heartbeat_period_s = a.heartbeat_period;
    config.mocap = MocapConfig {
        rate_hz: a.mocap_rate,
        noise_xy: a.mocap_noise_xy,
        noise_theta: a.mocap_noise_theta,
        latency_s: a.mocap_latency,
        latency_jitter_s: a.var.mocap_jitter,
        drop_probability: a.mocap_drop,
        seed: a.seed,
    };
    config.physics = PhysicsConfig {
        dt: 1.0 / a.physics_hz,
        mass: a.mass,
        mu_table: a.mu_table,
        mu_pusher: a.mu_c,
        height: a.height,
        pusher_radius: a.pusher_radius,
        ..PhysicsConfig::default()
    };
    if let Some(seed) = a.var.randomize {
        Variation::draw(seed).apply(&mut config.physics, &mut config.mocap);
    }
    let var = &mut config.physics.variation;
    var.support_cell = a.var.support_cell;
    if let Some([kp, kv]) = a.var.pusher_pd {
        var.drive = PusherDrive::Pd { kp, kv };
    }
    if let Some(d) = a.var.com_offset {
        var.com_offset = d;
    }
    if let Some([direction, strength]) = a.var.pressure {
        var.pressure = Some(PressureGradient { direction, strength });
    }
    if let Some([amplitude, wavelength, direction, phase]) = a.var.table_friction_field {
        var.friction_field = Some(FrictionField {
            amplitude,
            wavelength,
            direction,
            phase,
        });
    }
    if a.var.frictionless {
        config.physics.mu_pusher = 0.0;
    }
    // The configuration as one variation, to print it.
    let shown = Variation {
        mu_table: config.physics.mu_table,
        mu_pusher: config.physics.mu_pusher,
        physics: config.physics.variation.clone(),
        mocap_noise_xy: config.mocap.noise_xy,
        mocap_noise_theta: config.mocap.noise_theta,
        mocap_latency_s: config.mocap.latency_s,
        mocap_jitter_s: config.mocap.latency_jitter_s,
        mocap_drop: config.mocap.drop_probability,
    };
    let zenoh = super::live::ZenohArgs {
        connect: a.zenoh_connect.clone(),
        listen: a.zenoh_listen.clone(),
        multicast_scouting: a.multicast_scouting,
        security: a.zenoh_security.clone(),
    }
    .over(ZenohOptions::cell());
    // Checked before the physics starts, naming the flag.
    zenoh.to_config().context("zenoh")?;
    let start = config.start;
    let (name, can_lift, rate) = (config.object.name().to_string(), config.can_lift, config.mocap.rate_hz);
    let cell = SimCell::start_with(config, &zenoh).context("starting the simulated cell")?;
    let mut where_ = Vec::new();
    let (mut connect, mut listen) = zenoh.endpoints();
    if let Some(f) = &zenoh.config_file {
        where_.push(format!("zenoh config {}", f.display()));
        if zenoh.default_endpoints {
            // The file may name the endpoints; zenoh logs them.
            (connect, listen) = (Vec::new(), Vec::new());
        }
    }
    if !listen.is_empty() {
        where_.push(format!("listening on {}", listen.join(", ")));
    }
    if !connect.is_empty() {
        where_.push(format!("connecting to {}", connect.join(", ")));
    }
    if zenoh.tls.is_some() {
        where_.push("mutual TLS".to_string());
    }
    println!(
        "cell-sim {}: {}; serving switchpush/cells/{}/* (protocol v1, simulated, {}), {} at ({}, {}, {}), mocap {} Hz; Ctrl-C to stop",
        a.cell,
        where_.join(", "),
        a.cell,
        if can_lift { "can lift" } else { "planar" },
        name,
        start[0],
        start[1],
        start[2],
        rate
    );
    println!("cell-sim {}: physics: {}", a.cell, shown.summary());
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the signal handler")?;
    rt.block_on(async {
        let mut tick = tokio::time::interval(std::time::Duration::from_millis(200));
        loop {
            tokio::select! {
                r = tokio::signal::ctrl_c() => return r.context("waiting for Ctrl-C"),
                _ = tick.tick() => if !cell.is_running() { bail!("the cell's physics thread stopped") },
            }
        }
    })?;
    cell.stop().context("stopping the cell")?;
    eprintln!("cell-sim {}: stopped", a.cell);
    Ok(())
}
