//! Source axis conventions and the change into the canonical frame
//! (+Z up, front −Y; see `crate::mesh`).

use super::Mesh;

/// A signed coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Axis {
    PosX,
    NegX,
    PosY,
    NegY,
    PosZ,
    NegZ,
}

impl Axis {
    pub fn vector(self) -> [f32; 3] {
        match self {
            Axis::PosX => [1.0, 0.0, 0.0],
            Axis::NegX => [-1.0, 0.0, 0.0],
            Axis::PosY => [0.0, 1.0, 0.0],
            Axis::NegY => [0.0, -1.0, 0.0],
            Axis::PosZ => [0.0, 0.0, 1.0],
            Axis::NegZ => [0.0, 0.0, -1.0],
        }
    }
}

/// Which source axes point up and towards the object's front.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FrameSpec {
    pub up: Axis,
    pub front: Axis,
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl FrameSpec {
    /// ShapeNetCore's convention: up +Y, front −Z.
    pub const SHAPENET: FrameSpec = FrameSpec {
        up: Axis::PosY,
        front: Axis::NegZ,
    };
    /// The canonical frame itself: up +Z, front −Y.
    pub const CANONICAL: FrameSpec = FrameSpec {
        up: Axis::PosZ,
        front: Axis::NegY,
    };

    /// `None` when up and front are parallel.
    pub fn rows(&self) -> Option<[[f32; 3]; 3]> {
        let up = self.up.vector();
        let front = self.front.vector();
        if dot(up, front).abs() > 0.5 {
            return None;
        }
        // Canonical axes expressed in source coordinates:
        // z = up, y = -front, x = y × z.
        let y = [-front[0], -front[1], -front[2]];
        let x = cross(y, up);
        Some([x, y, up])
    }

    /// Rotates the mesh from this source convention into the canonical frame.
    pub fn to_canonical(&self, mesh: &mut Mesh) {
        let Some(r) = self.rows() else { return };
        for p in &mut mesh.positions {
            let q = *p;
            *p = [dot(r[0], q), dot(r[1], q), dot(r[2], q)];
        }
    }
}

/// Centres the mesh on its bounding box and scales its longest side to 1.
pub fn normalise(mesh: &mut Mesh) {
    let Some(b) = mesh.bounds() else { return };
    let c = b.center();
    let s = b.size();
    let longest = s[0].max(s[1]).max(s[2]);
    let scale = if longest > 0.0 { 1.0 / longest } else { 1.0 };
    for p in &mut mesh.positions {
        for k in 0..3 {
            p[k] = (p[k] - c[k]) * scale;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapenet_up_and_front_map_to_canonical() {
        let mut m = Mesh::from_triangles(
            vec![[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]],
            vec![[0, 1, 2]],
        );
        FrameSpec::SHAPENET.to_canonical(&mut m);
        // source up (+Y) → canonical +Z; source front (−Z) → canonical −Y.
        assert_eq!(m.positions[0], [0.0, 0.0, 1.0]);
        assert_eq!(m.positions[1], [0.0, -1.0, 0.0]);
        // right-handed: the viewer's right when facing the front is source
        // −X (look along +Z with +Y up) and canonical +X.
        assert_eq!(m.positions[2], [-1.0, 0.0, 0.0]);
    }
}
