//! `switchpush objects`: list the built-in objects, show one as text, JSON
//! or an SVG drawing.

use crate::args;
use anyhow::Result;
use clap::{Args, Subcommand};
use serde_json::json;
use std::path::PathBuf;
use switchpush_core::Object;

#[derive(Args)]
pub struct ObjectsArgs {
    #[command(subcommand)]
    action: Option<Action>,
}

#[derive(Subcommand)]
enum Action {
    /// List the built-in objects (the default).
    List,
    /// Show one object: a built-in name, or a JSON object file.
    Show {
        /// Built-in name (T, L, triangle, trapezoid) or path to a JSON file.
        name: String,
        /// Print JSON in the object frame {B}, SI units.
        #[arg(long)]
        json: bool,
        /// Draw the object to this SVG file.
        #[arg(long, value_name = "FILE")]
        svg: Option<PathBuf>,
    },
    /// Register a custom object file on a running server.
    Register {
        /// A JSON object file.
        file: PathBuf,
        #[command(flatten)]
        conn: super::client::Conn,
    },
}

pub fn run(a: ObjectsArgs) -> Result<()> {
    match a.action.unwrap_or(Action::List) {
        Action::List => {
            println!(
                "{:<10} {:>9} {:>7} {:>6}  push points",
                "name", "area mm²", "h mm", "|C|"
            );
            for o in Object::builtins() {
                println!(
                    "{:<10} {:>9.0} {:>7.2} {:>6}  {}",
                    o.name(),
                    o.polygon().area() * 1e6,
                    o.limit_surface().h * 1e3,
                    o.push_points().len(),
                    o.push_points()
                        .iter()
                        .map(|p| format!("#{}", p.id))
                        .collect::<Vec<_>>()
                        .join(" ")
                );
            }
            Ok(())
        }
        Action::Register { file, conn } => super::client::register_object(&file, conn),
        Action::Show { name, json, svg } => {
            let object = args::load_object(&name)?;
            if let Some(path) = &svg {
                args::write_file(path, &switchpush_viz::object_svg(&object)?)?;
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&object_json(&object))?);
            } else if svg.is_none() {
                print_text(&object);
            }
            Ok(())
        }
    }
}

/// The object as `switchpush objects show NAME --json` prints it.
pub fn object_json(o: &Object) -> serde_json::Value {
    json!({
        "name": o.name(),
        "polygon": o.polygon().to_xy(),
        "com": [o.com().x, o.com().y],
        "h": o.limit_surface().h,
        "h_derived": o.h_derived(),
        "area": o.polygon().area(),
        "pusher_radius": o.pusher_radius(),
        "push_points": o.push_points().iter().map(|p| json!({
            "id": p.id,
            "x": p.position.x,
            "y": p.position.y,
            "normal": [p.normal.x, p.normal.y],
        })).collect::<Vec<_>>(),
    })
}

fn print_text(o: &Object) {
    let m = o.polygon().second_moments();
    println!("{} (object frame {{B}}, metres)", o.name());
    println!("  area            {:.6} m²", o.polygon().area());
    println!("  CoM             ({:.4}, {:.4})", o.com().x, o.com().y);
    println!(
        "  h               {:.4} m ({})",
        o.limit_surface().h,
        if o.h_derived() {
            "mean distance from the CoM"
        } else {
            "given"
        }
    );
    println!("  polar moment    {:.3e} m⁴ about the CoM", m.polar());
    println!("  pusher radius   {:.4} m", o.pusher_radius());
    println!(
        "  vertices        {}",
        o.polygon()
            .to_xy()
            .iter()
            .map(|v| format!("({:.4}, {:.4})", v[0], v[1]))
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!("  push points");
    for p in o.push_points() {
        println!(
            "    #{:<2} ({:>7.4}, {:>7.4})  inward normal ({:>6.3}, {:>6.3})",
            p.id, p.position.x, p.position.y, p.normal.x, p.normal.y
        );
    }
}
