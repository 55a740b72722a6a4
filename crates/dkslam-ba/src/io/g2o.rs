//! g2o and GTSAM pose-graph files (3-D).
//!
//! Records (one per line; other record types are an error naming the line):
//! - `VERTEX_SE3:QUAT id x y z qx qy qz qw` and `EDGE_SE3:QUAT i j x y z qx qy qz qw` followed
//!   by the 21 upper-triangular entries of the 6x6 information matrix (g2o). g2o's residual
//!   uses the quaternion's vector part (about half the rotation angle); the information is
//!   converted to this crate's `[rho, phi]` residual by scaling its rotation rows and columns
//!   by 1/2.
//! - `VERTEX3 id x y z roll pitch yaw` and `EDGE3 i j x y z roll pitch yaw` + 21 entries (GTSAM;
//!   `R = Rz(yaw) Ry(pitch) Rx(roll)`, the information taken as given for `[rho, phi]`).
//! - `FIX id` holds a vertex fixed.
//!
//! Files without vertices (GTSAM's sphere2500) start from the composition of the edges along a
//! spanning tree grown from the first node in file order.

use std::collections::BTreeMap;
use std::path::Path;

use dkslam_geom::Se3;
use nalgebra::{Matrix6, Quaternion, UnitQuaternion, Vector3};

use super::{read_text, Tokens};
use crate::error::Result;
use crate::pose_graph::Se3PoseGraph;

/// A pose graph read from a file, with the file's vertex ids.
#[derive(Clone, Debug)]
pub struct LoadedPoseGraph {
    /// The graph; node `k` is the vertex with id `ids[k]` (ids ascending).
    pub graph: Se3PoseGraph,
    /// The file's vertex ids.
    pub ids: Vec<u64>,
    /// Whether the file had vertex records (otherwise nodes come from chained edges).
    pub had_vertices: bool,
}

/// Reads a g2o or GTSAM 3-D pose graph.
pub fn read_pose_graph(path: &Path) -> Result<LoadedPoseGraph> {
    parse_pose_graph(&read_text(path)?, path)
}

fn read_info(t: &mut Tokens<'_>) -> Result<Matrix6<f64>> {
    let mut m = Matrix6::zeros();
    for i in 0..6 {
        for j in i..6 {
            let v = t.f64("an information matrix entry")?;
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
    Ok(m)
}

fn quat(t: &mut Tokens<'_>) -> Result<UnitQuaternion<f64>> {
    let qx = t.f64("qx")?;
    let qy = t.f64("qy")?;
    let qz = t.f64("qz")?;
    let qw = t.f64("qw")?;
    let q = Quaternion::new(qw, qx, qy, qz);
    if q.norm().is_nan() || q.norm() <= 1e-9 {
        return Err(t.error("quaternion has zero norm"));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

fn rpy(t: &mut Tokens<'_>) -> Result<UnitQuaternion<f64>> {
    let roll = t.f64("roll")?;
    let pitch = t.f64("pitch")?;
    let yaw = t.f64("yaw")?;
    Ok(UnitQuaternion::from_euler_angles(roll, pitch, yaw))
}

fn vec3(t: &mut Tokens<'_>) -> Result<Vector3<f64>> {
    Ok(Vector3::new(t.f64("x")?, t.f64("y")?, t.f64("z")?))
}

/// A translation, then the rotation: roll-pitch-yaw with `euler` (GTSAM's `VERTEX3` and
/// `EDGE3`), else a quaternion.
fn pose(t: &mut Tokens<'_>, euler: bool) -> Result<(Vector3<f64>, UnitQuaternion<f64>)> {
    let p = vec3(t)?;
    let q = if euler { rpy(t)? } else { quat(t)? };
    Ok((p, q))
}

/// Parses pose-graph text (`path` only names the source in errors).
pub fn parse_pose_graph(text: &str, path: &Path) -> Result<LoadedPoseGraph> {
    let mut vertices: BTreeMap<u64, Se3> = BTreeMap::new();
    let mut edges: Vec<(u64, u64, Se3, Matrix6<f64>, usize)> = Vec::new();
    let mut fixed: Vec<(u64, usize)> = Vec::new();
    let mut half_rotation = Matrix6::identity();
    for d in 3..6 {
        half_rotation[(d, d)] = 0.5;
    }
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut t = Tokens::new(line, path);
        let tag = t.next_token("a record type")?;
        let line_no = i + 1;
        let relocate = |e: crate::BaError| match e {
            crate::BaError::Parse { path, message, .. } => crate::BaError::Parse {
                path,
                line: line_no,
                message,
            },
            other => other,
        };
        let mut record = || -> Result<()> {
            match tag {
                "VERTEX_SE3:QUAT" | "VERTEX3" => {
                    let id = t.usize("a vertex id")? as u64;
                    let (p, q) = pose(&mut t, tag == "VERTEX3")?;
                    if vertices.insert(id, Se3::new(q, p)).is_some() {
                        return Err(t.error(format!("vertex {id} is defined twice")));
                    }
                }
                "EDGE_SE3:QUAT" | "EDGE3" => {
                    let a = t.usize("an edge's first vertex")? as u64;
                    let b = t.usize("an edge's second vertex")? as u64;
                    let (p, q) = pose(&mut t, tag == "EDGE3")?;
                    let mut info = read_info(&mut t)?;
                    if tag == "EDGE_SE3:QUAT" {
                        info = half_rotation * info * half_rotation;
                    }
                    if a == b {
                        return Err(t.error(format!("edge connects vertex {a} to itself")));
                    }
                    edges.push((a, b, Se3::new(q, p), info, line_no));
                }
                "FIX" => {
                    let id = t.usize("a vertex id")? as u64;
                    fixed.push((id, line_no));
                }
                "VERTEX_SE2" | "EDGE_SE2" | "VERTEX2" | "EDGE2" => {
                    return Err(t.error(format!(
                        "`{tag}`: 2-D pose graphs are not supported (3-D SE3 records only)"
                    )));
                }
                other => return Err(t.error(format!("unknown record type `{other}`"))),
            }
            if !t.at_end() {
                return Err(t.error(format!("unexpected extra values in a `{tag}` record")));
            }
            Ok(())
        };
        record().map_err(relocate)?;
    }
    let had_vertices = !vertices.is_empty();
    let err = |line: usize, message: String| crate::BaError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    if !had_vertices {
        // Chain the edges from the first edge's first vertex.
        let Some(&(root, ..)) = edges.first() else {
            return Err(err(1, "no vertices and no edges".into()));
        };
        vertices.insert(root, Se3::identity());
        let mut changed = true;
        while changed {
            changed = false;
            for (a, b, z, _, _) in &edges {
                match (vertices.get(a).copied(), vertices.contains_key(b)) {
                    (Some(ta), false) => {
                        vertices.insert(*b, ta * *z);
                        changed = true;
                    }
                    (None, true) => {
                        let tb = vertices[b];
                        vertices.insert(*a, tb * z.inverse());
                        changed = true;
                    }
                    _ => {}
                }
            }
        }
    }
    let ids: Vec<u64> = vertices.keys().copied().collect();
    let index: BTreeMap<u64, usize> = ids.iter().enumerate().map(|(k, id)| (*id, k)).collect();
    let mut graph = Se3PoseGraph::new();
    for pose in vertices.values() {
        graph.add_node(*pose);
    }
    for (a, b, z, info, line) in edges {
        let (Some(&ia), Some(&ib)) = (index.get(&a), index.get(&b)) else {
            return Err(err(
                line,
                format!("edge {a}-{b} names a vertex that is not defined (or not connected)"),
            ));
        };
        graph.add_edge(ia, ib, z, info);
    }
    for (id, line) in fixed {
        let Some(&k) = index.get(&id) else {
            return Err(err(line, format!("FIX names undefined vertex {id}")));
        };
        graph.fixed[k] = true;
    }
    Ok(LoadedPoseGraph {
        graph,
        ids,
        had_vertices,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_g2o_and_gtsam_records() {
        let g2o = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\n\
                   EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 4\nFIX 0\n";
        let g = parse_pose_graph(g2o, Path::new("a.g2o")).expect("valid");
        assert_eq!(g.graph.nodes.len(), 2);
        assert!(g.graph.fixed[0]);
        assert!((g.graph.edges[0].information[(3, 3)] - 1.0).abs() < 1e-12);
        let gtsam = "EDGE3 0 1 1 0 0 0 0 0.5 10 0 0 0 0 0 10 0 0 0 0 10 0 0 0 100 0 0 100 0 25\n\
                     EDGE3 1 2 1 0 0 0 0 0.5 10 0 0 0 0 0 10 0 0 0 0 10 0 0 0 100 0 0 100 0 25\n";
        let g = parse_pose_graph(gtsam, Path::new("b.txt")).expect("valid");
        assert!(!g.had_vertices);
        assert_eq!(g.graph.nodes.len(), 3);
        // chained: second node at (1,0,0) rotated by yaw 0.5, third one more metre along it
        let p2 = g.graph.nodes[2].translation;
        assert!((p2 - Vector3::new(1.0 + 0.5f64.cos(), 0.5f64.sin(), 0.0)).norm() < 1e-12);
        assert!(g.graph.cost() < 1e-20);
    }

    #[test]
    fn errors_name_the_line_and_record() {
        let e = parse_pose_graph(
            "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE2 1 0 0 0\n",
            Path::new("x.g2o"),
        )
        .expect_err("2-D")
        .to_string();
        assert!(e.starts_with("x.g2o:2:") && e.contains("2-D"), "{e}");
        let e = parse_pose_graph("EDGE3 0 1 1 0 0 0 0\n", Path::new("y.txt"))
            .expect_err("short")
            .to_string();
        assert!(e.starts_with("y.txt:1:"), "{e}");
        let e = parse_pose_graph("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nEDGE_SE3:QUAT 0 5 1 0 0 0 0 0 1 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1\n", Path::new("z.g2o"))
            .expect_err("undefined")
            .to_string();
        assert!(e.starts_with("z.g2o:2:") && e.contains("0-5"), "{e}");
    }
}
