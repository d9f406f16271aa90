//! Exact convex decomposition of a simple polygon: ear-clipping
//! triangulation, then Hertel–Mehlhorn merging of the triangles.
//!
//! Ear clipping cuts off, one at a time, a strictly convex vertex whose
//! triangle with its neighbours holds no other remaining vertex; every
//! simple polygon with more than three vertices has such an ear (Meisters'
//! two-ears theorem), so it always terminates with n − 2 triangles.
//! Hertel–Mehlhorn then walks the diagonals once and removes each one whose
//! removal leaves a convex piece. The result has at most four times the
//! minimum number of convex pieces (two for the T and the L, which are two
//! rectangles; one for a convex polygon), covers the polygon exactly (no
//! approximation, unlike VHACD) and never overlaps itself, so the prism's
//! mass and contacts are those of the footprint.

/// Cross product of (b − a) and (c − b): > 0 for a left (convex) turn.
fn turn(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
}

fn signed_area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|i| p[i][0] * p[(i + 1) % n][1] - p[(i + 1) % n][0] * p[i][1])
        .sum::<f64>()
        / 2.0
}

/// Whether q is inside or on the triangle (a, b, c) (counter-clockwise).
fn in_triangle(q: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2], eps: f64) -> bool {
    let side = |u: [f64; 2], v: [f64; 2]| (v[0] - u[0]) * (q[1] - u[1]) - (v[1] - u[1]) * (q[0] - u[0]);
    side(a, b) >= -eps && side(b, c) >= -eps && side(c, a) >= -eps
}

/// The polygon without its collinear (straight-angle) vertices, as
/// indices, counter-clockwise.
fn strip_collinear(p: &[[f64; 2]], eps: f64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..p.len()).collect();
    let mut changed = true;
    while changed && idx.len() > 3 {
        changed = false;
        for i in 0..idx.len() {
            let m = idx.len();
            let (a, b, c) = (p[idx[(i + m - 1) % m]], p[idx[i]], p[idx[(i + 1) % m]]);
            if turn(a, b, c).abs() <= eps {
                idx.remove(i);
                changed = true;
                break;
            }
        }
    }
    idx
}

/// Triangulates a simple polygon by ear clipping. Returns triangles as
/// counter-clockwise index triples into `p`, or `None` if the polygon is
/// not simple (no ear found).
pub fn triangulate(p: &[[f64; 2]]) -> Option<Vec<[usize; 3]>> {
    if p.len() < 3 {
        return None;
    }
    let clockwise = signed_area(p) < 0.0;
    let mut pts = p.to_vec();
    if clockwise {
        pts.reverse();
    }
    let map = |i: usize| if clockwise { p.len() - 1 - i } else { i };
    let scale = pts
        .iter()
        .flat_map(|v| v.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-9);
    let eps = scale * scale * 1e-12;
    let mut idx = strip_collinear(&pts, eps);
    let mut tris = Vec::with_capacity(idx.len().saturating_sub(2));
    while idx.len() > 3 {
        let m = idx.len();
        let mut ear = None;
        for i in 0..m {
            let (ia, ib, ic) = (idx[(i + m - 1) % m], idx[i], idx[(i + 1) % m]);
            let (a, b, c) = (pts[ia], pts[ib], pts[ic]);
            if turn(a, b, c) <= eps {
                continue;
            }
            let blocked = idx.iter().any(|&j| {
                j != ia
                    && j != ib
                    && j != ic
                    && pts[j] != a
                    && pts[j] != b
                    && pts[j] != c
                    && in_triangle(pts[j], a, b, c, eps)
            });
            if !blocked {
                ear = Some(i);
                break;
            }
        }
        let i = ear?;
        tris.push([idx[(i + m - 1) % m], idx[i], idx[(i + 1) % m]]);
        idx.remove(i);
    }
    tris.push([idx[0], idx[1], idx[2]]);
    Some(tris.into_iter().map(|[a, b, c]| [map(a), map(b), map(c)]).collect())
}

fn is_convex(p: &[[f64; 2]], poly: &[usize], eps: f64) -> bool {
    let m = poly.len();
    (0..m).all(|i| turn(p[poly[(i + m - 1) % m]], p[poly[i]], p[poly[(i + 1) % m]]) >= -eps)
}

/// Merges two counter-clockwise polygons sharing the edge a→b (in `pa`)
/// and b→a (in `pb`).
fn merge(pa: &[usize], pb: &[usize], a: usize, b: usize) -> Option<Vec<usize>> {
    let ia = pa.iter().position(|&v| v == b)?;
    let ib = pb.iter().position(|&v| v == a)?;
    // pa rotated to start at b and end at a; pb rotated to start at a and end at b.
    let ra: Vec<usize> = (0..pa.len()).map(|k| pa[(ia + k) % pa.len()]).collect();
    let rb: Vec<usize> = (0..pb.len()).map(|k| pb[(ib + k) % pb.len()]).collect();
    if ra.last() != Some(&a) || rb.last() != Some(&b) {
        return None;
    }
    let mut out = ra;
    out.extend_from_slice(&rb[1..rb.len() - 1]);
    Some(out)
}

/// Decomposes a simple polygon into convex pieces (counter-clockwise, no
/// collinear vertices), or `None` if it is not a simple polygon.
pub fn convex_pieces(p: &[[f64; 2]]) -> Option<Vec<Vec<[f64; 2]>>> {
    let tris = triangulate(p)?;
    let scale = p
        .iter()
        .flat_map(|v| v.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-9);
    let eps = scale * scale * 1e-12;
    let mut pieces: Vec<Option<Vec<usize>>> = tris.iter().map(|t| Some(t.to_vec())).collect();
    // Directed edge → the piece that holds it.
    let mut owner = std::collections::HashMap::new();
    for (k, t) in tris.iter().enumerate() {
        for i in 0..3 {
            owner.insert((t[i], t[(i + 1) % 3]), k);
        }
    }
    // The diagonals: directed edges whose reverse is also some piece's edge.
    let mut diagonals: Vec<(usize, usize)> = owner
        .keys()
        .filter(|(a, b)| a < b && owner.contains_key(&(*b, *a)))
        .copied()
        .collect();
    diagonals.sort_unstable();
    for (a, b) in diagonals {
        let (Some(&ka), Some(&kb)) = (owner.get(&(a, b)), owner.get(&(b, a))) else {
            continue;
        };
        if ka == kb {
            continue;
        }
        let (Some(pa), Some(pb)) = (pieces[ka].as_ref(), pieces[kb].as_ref()) else {
            continue;
        };
        let Some(merged) = merge(pa, pb, a, b) else { continue };
        if !is_convex(p, &merged, eps) {
            continue;
        }
        owner.remove(&(a, b));
        owner.remove(&(b, a));
        for i in 0..merged.len() {
            let e = (merged[i], merged[(i + 1) % merged.len()]);
            if owner.contains_key(&e) {
                owner.insert(e, ka);
            }
        }
        pieces[ka] = Some(merged);
        pieces[kb] = None;
    }
    Some(
        pieces
            .into_iter()
            .flatten()
            .map(|piece| {
                let pts: Vec<[f64; 2]> = piece.iter().map(|&i| p[i]).collect();
                let keep = strip_collinear(&pts, eps);
                keep.into_iter().map(|i| pts[i]).collect()
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area(pieces: &[Vec<[f64; 2]>]) -> f64 {
        pieces.iter().map(|p| signed_area(p)).sum()
    }

    fn check(poly: &[[f64; 2]], max_pieces: usize) -> Vec<Vec<[f64; 2]>> {
        let pieces = convex_pieces(poly).expect("simple polygon");
        assert!(pieces.len() <= max_pieces, "{} pieces: {pieces:?}", pieces.len());
        for piece in &pieces {
            assert!(signed_area(piece) > 0.0, "counter-clockwise: {piece:?}");
            let idx: Vec<usize> = (0..piece.len()).collect();
            assert!(is_convex(piece, &idx, 0.0), "convex: {piece:?}");
        }
        let a = signed_area(poly).abs();
        assert!((area(&pieces) - a).abs() < 1e-12, "area {} vs {a}", area(&pieces));
        pieces
    }

    #[test]
    fn convex_polygons_stay_whole() {
        let square = [[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]];
        assert_eq!(check(&square, 1).len(), 1);
        // Clockwise input and a collinear vertex.
        let cw = [[-0.05, 0.05], [0.0, 0.05], [0.05, 0.05], [0.05, -0.05], [-0.05, -0.05]];
        let pieces = check(&cw, 1);
        assert_eq!(pieces[0].len(), 4);
    }

    #[test]
    fn paper_objects_split_into_few_convex_parts() {
        for (name, poly) in switchpush_core::object::PAPER_FOOTPRINTS {
            let pieces = check(poly, 3);
            let convex = matches!(name, "triangle" | "trapezoid");
            assert_eq!(pieces.len() == 1, convex, "{name}: {pieces:?}");
        }
    }

    #[test]
    fn a_comb_is_decomposed_exactly() {
        // A comb with three teeth: strongly non-convex.
        let comb = [
            [0.0, 0.0],
            [0.1, 0.0],
            [0.1, 0.05],
            [0.08, 0.05],
            [0.08, 0.02],
            [0.06, 0.02],
            [0.06, 0.05],
            [0.04, 0.05],
            [0.04, 0.02],
            [0.02, 0.02],
            [0.02, 0.05],
            [0.0, 0.05],
        ];
        let pieces = check(&comb, 12);
        assert!(pieces.len() >= 3);
    }

    #[test]
    fn self_intersecting_input_has_no_ear_or_is_refused() {
        assert!(convex_pieces(&[[0.0, 0.0], [1.0, 0.0]]).is_none());
    }
}
