//! A reader for 2D g2o pose graphs (`VERTEX_SE2`, `EDGE_SE2`), used to test
//! the optimiser on the standard benchmark graphs.

use nalgebra::{Matrix3, Vector3};

use super::optimizer::PoseConstraint;

/// A pose graph read from a g2o file.
#[derive(Debug, Clone, Default)]
pub struct G2oGraph {
    /// Initial poses, by index (vertex ids are mapped to 0..n in file order).
    pub poses: Vec<Vector3<f64>>,
    /// The vertex id of each pose.
    pub ids: Vec<i64>,
    /// The edges.
    pub constraints: Vec<PoseConstraint>,
}

/// Parses g2o 2D text; other line types are ignored.
pub fn parse(text: &str) -> Result<G2oGraph, String> {
    let mut g = G2oGraph::default();
    let mut index = std::collections::HashMap::new();
    for (n, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let num = |i: usize| -> Result<f64, String> {
            f.get(i)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| format!("line {}: bad field {i}", n + 1))
        };
        match f.first().copied() {
            Some("VERTEX_SE2") => {
                let id = num(1)? as i64;
                index.insert(id, g.poses.len());
                g.ids.push(id);
                g.poses.push(Vector3::new(num(2)?, num(3)?, num(4)?));
            }
            Some("EDGE_SE2") => {
                let a = *index
                    .get(&(num(1)? as i64))
                    .ok_or_else(|| format!("line {}: unknown vertex", n + 1))?;
                let b = *index
                    .get(&(num(2)? as i64))
                    .ok_or_else(|| format!("line {}: unknown vertex", n + 1))?;
                let (i11, i12, i13, i22, i23, i33) =
                    (num(6)?, num(7)?, num(8)?, num(9)?, num(10)?, num(11)?);
                g.constraints.push(PoseConstraint {
                    a,
                    b,
                    measurement: Vector3::new(num(3)?, num(4)?, num(5)?),
                    information: Matrix3::new(i11, i12, i13, i12, i22, i23, i13, i23, i33),
                    huber: None,
                });
            }
            _ => {}
        }
    }
    Ok(g)
}
