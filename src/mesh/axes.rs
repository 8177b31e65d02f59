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
pub struct Axes {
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

impl Axes {
    /// ShapeNetCore's convention: up +Y, front −Z.
    pub const SHAPENET: Axes = Axes {
        up: Axis::PosY,
        front: Axis::NegZ,
    };
    /// The canonical frame itself: up +Z, front −Y.
    pub const CANONICAL: Axes = Axes {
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

/// An axis string that is not one of `+x -x +y -y +z -z`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("unknown axis {0:?} (expected one of +x, -x, +y, -y, +z, -z)")]
    UnknownAxis(String),
    #[error("up {up} and front {front} are parallel; they must be perpendicular")]
    Parallel { up: Axis, front: Axis },
}

impl std::str::FromStr for Axis {
    type Err = FrameError;
    /// Parses `+x`, `-y`, `z` (no sign = positive), case-insensitive.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "+x" | "x" => Ok(Axis::PosX),
            "-x" => Ok(Axis::NegX),
            "+y" | "y" => Ok(Axis::PosY),
            "-y" => Ok(Axis::NegY),
            "+z" | "z" => Ok(Axis::PosZ),
            "-z" => Ok(Axis::NegZ),
            _ => Err(FrameError::UnknownAxis(s.to_string())),
        }
    }
}

impl std::fmt::Display for Axis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Axis::PosX => "+x",
            Axis::NegX => "-x",
            Axis::PosY => "+y",
            Axis::NegY => "-y",
            Axis::PosZ => "+z",
            Axis::NegZ => "-z",
        })
    }
}

impl Axes {
    /// A source convention, refusing parallel up and front axes.
    pub fn new(up: Axis, front: Axis) -> Result<Self, FrameError> {
        let f = Axes { up, front };
        f.rows()
            .map(|_| f)
            .ok_or(FrameError::Parallel { up, front })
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
        Axes::SHAPENET.to_canonical(&mut m);
        // source up (+Y) → canonical +Z; source front (−Z) → canonical −Y.
        assert_eq!(m.positions[0], [0.0, 0.0, 1.0]);
        assert_eq!(m.positions[1], [0.0, -1.0, 0.0]);
        // right-handed: the viewer's right when facing the front is source
        // −X (look along +Z with +Y up) and canonical +X.
        assert_eq!(m.positions[2], [-1.0, 0.0, 0.0]);
    }

    #[test]
    fn axes_parse_and_parallel_frames_are_refused() {
        assert_eq!("+y".parse::<Axis>().unwrap(), Axis::PosY);
        assert_eq!("-Z".parse::<Axis>().unwrap(), Axis::NegZ);
        assert_eq!("x".parse::<Axis>().unwrap(), Axis::PosX);
        assert!("up".parse::<Axis>().is_err());
        assert_eq!(Axes::new(Axis::PosY, Axis::NegZ).unwrap(), Axes::SHAPENET);
        assert!(Axes::new(Axis::PosY, Axis::NegY).is_err());
        for a in ["+x", "-x", "+y", "-y", "+z", "-z"] {
            assert_eq!(a.parse::<Axis>().unwrap().to_string(), a);
        }
    }
}
