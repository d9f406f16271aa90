//! Value parsers shared by the subcommands, and object lookup by name or file.

use anyhow::{Context, Result};
use std::path::Path;
use switchpush_core::{Object, ObjectSpec, Pose};

/// Parses `N1,N2,...` into exactly `K` finite numbers.
fn numbers<const K: usize>(s: &str, what: &str) -> Result<[f64; K], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != K {
        return Err(format!(
            "expected {what} ({K} comma-separated numbers), got {} value(s)",
            parts.len()
        ));
    }
    let mut out = [0.0; K];
    for (i, p) in parts.iter().enumerate() {
        let v: f64 = p
            .parse()
            .map_err(|_| format!("{p:?} is not a number (expected {what})"))?;
        if !v.is_finite() {
            return Err(format!("{p:?} is not a finite number"));
        }
        out[i] = v;
    }
    Ok(out)
}

/// `X,Y,THETA` in metres and radians.
pub fn pose(s: &str) -> Result<Pose, String> {
    let [x, y, theta] = numbers::<3>(s, "X,Y,THETA")?;
    Ok(Pose::new(x, y, theta))
}

/// `VX,VY`.
pub fn vec2(s: &str) -> Result<[f64; 2], String> {
    numbers::<2>(s, "VX,VY")
}

/// A finite number.
pub fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{s:?} is not a finite number"))
    }
}

/// A built-in object by name, or a custom object from a JSON file (any
/// argument that names an existing file or ends in `.json`).
pub fn load_object(name_or_path: &str) -> Result<Object> {
    let path = Path::new(name_or_path);
    if name_or_path.ends_with(".json") || path.is_file() {
        let text = std::fs::read_to_string(path).with_context(|| format!("object file {name_or_path}"))?;
        let spec: ObjectSpec = serde_json::from_str(&text)
            .with_context(|| format!("object file {name_or_path}: not a valid object description"))?;
        return Object::from_spec(&spec).with_context(|| format!("object file {name_or_path}"));
    }
    Ok(Object::builtin(name_or_path)?)
}

/// Writes `text` to `path`, naming the file on failure.
pub fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}
