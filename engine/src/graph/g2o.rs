//! 2D g2o pose graphs (`VERTEX_SE2`, `EDGE_SE2`): read, to test the
//! optimiser on the standard benchmark graphs; written, so that a run's
//! final pose graph can be inspected with g2o's tools or re-solved.

use std::fmt::Write;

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

impl G2oGraph {
    /// The graph as g2o text: one `VERTEX_SE2` per pose, `FIX` on the
    /// first (the gauge the optimiser holds), one `EDGE_SE2` per
    /// constraint with the upper triangle of its information matrix.
    /// Edges with a Huber loss come after a `# robust` comment line that
    /// gives the scale: g2o files cannot carry a loss, and [`parse`] reads
    /// them back without it. Numbers are printed exactly (shortest
    /// round-trip form), so parsing the text gives this graph back.
    ///
    /// ```
    /// use mapwright_engine::graph::g2o;
    /// let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n\
    ///             EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n";
    /// let g = g2o::parse(text).unwrap();
    /// assert_eq!(g2o::parse(&g.to_text()).unwrap().constraints.len(), 1);
    /// ```
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        for (id, p) in self.ids.iter().zip(&self.poses) {
            let _ = writeln!(out, "VERTEX_SE2 {id} {} {} {}", p.x, p.y, p.z);
        }
        if let Some(first) = self.ids.first() {
            let _ = writeln!(out, "FIX {first}");
        }
        let (plain, robust): (Vec<_>, Vec<_>) =
            self.constraints.iter().partition(|c| c.huber.is_none());
        let mut scale = None;
        for c in plain.into_iter().chain(robust) {
            if let Some(d) = c.huber.filter(|_| c.huber != scale) {
                scale = c.huber;
                let _ = writeln!(out, "# robust: Huber loss of scale {d} on sqrt(eᵀΩe)");
            }
            let (m, i) = (&c.measurement, &c.information);
            let _ = writeln!(
                out,
                "EDGE_SE2 {} {} {} {} {} {} {} {} {} {} {}",
                self.ids[c.a],
                self.ids[c.b],
                m.x,
                m.y,
                m.z,
                i[(0, 0)],
                i[(0, 1)],
                i[(0, 2)],
                i[(1, 1)],
                i[(1, 2)],
                i[(2, 2)],
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::optimizer::cost;

    #[test]
    fn written_text_parses_back_to_the_same_graph() {
        let info = Matrix3::new(4.0, 0.5, 0.1, 0.5, 3.0, 0.2, 0.1, 0.2, 9.0);
        let edge = |a, b, x: f64, huber| PoseConstraint {
            a,
            b,
            measurement: Vector3::new(x, -0.1 * x, 0.3 / x),
            information: info,
            huber,
        };
        let g = G2oGraph {
            poses: vec![
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(1.1, 0.2, 0.31),
                Vector3::new(std::f64::consts::PI, -1e-17, -3.0),
            ],
            ids: vec![7, 8, 20],
            constraints: vec![
                edge(0, 1, 1.0, None),
                edge(1, 2, 2.0, Some(1.0)),
                edge(0, 2, 3.0, None),
            ],
        };
        let text = g.to_text();
        let back = parse(&text).unwrap();
        assert_eq!(back.ids, g.ids);
        assert_eq!(back.poses, g.poses);
        assert_eq!(
            text.lines().filter(|l| l.starts_with("# robust")).count(),
            1
        );
        assert!(text.contains("FIX 7\n"));
        // The robust edge is written last; the loss is not read back.
        let order = [0, 2, 1];
        for (b, &i) in back.constraints.iter().zip(&order) {
            let c = &g.constraints[i];
            assert_eq!(
                (b.a, b.b, b.measurement, b.information),
                (c.a, c.b, c.measurement, c.information)
            );
            assert_eq!(b.huber, None);
        }
        assert_eq!(
            cost(&back.poses, &back.constraints).0,
            cost(&g.poses, &g.constraints).0
        );
    }
}
