//! From the pose network's outputs to a 6-DoF pose: the 3D box convention
//! shared with training, and PnP.
//!
//! # Box corner order
//! The network predicts the 2D projections of the 8 corners of the object's
//! 3D bounding box (canonical frame, centred at the origin, sides `dims`).
//! Corner `i` has coordinates `(sx·dx/2, sy·dy/2, sz·dz/2)` with
//! `sx = +1 if i & 1 else −1`, `sy = +1 if i & 2 else −1`,
//! `sz = +1 if i & 4 else −1` (x varies fastest). `tools/` uses the same order.

pub mod estimate;
pub mod grabcut;
pub mod input;
pub mod mask;
pub mod pnp;

use nalgebra::Vector3;

/// Corner `i` (0..8, corner order) of a centred box with side lengths `dims`.
pub fn box_corner(dims: [f64; 3], i: usize) -> Vector3<f64> {
    let s = |bit: usize| if i & bit != 0 { 0.5 } else { -0.5 };
    Vector3::new(s(1) * dims[0], s(2) * dims[1], s(4) * dims[2])
}

/// The 8 corners of a centred box with side lengths `dims`, in corner order.
pub fn box_corners(dims: [f64; 3]) -> [Vector3<f64>; 8] {
    std::array::from_fn(|i| box_corner(dims, i))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corner_order_is_x_fastest() {
        let c = box_corners([2.0, 4.0, 6.0]);
        assert_eq!(c[0], Vector3::new(-1.0, -2.0, -3.0));
        assert_eq!(c[1], Vector3::new(1.0, -2.0, -3.0));
        assert_eq!(c[2], Vector3::new(-1.0, 2.0, -3.0));
        assert_eq!(c[4], Vector3::new(-1.0, -2.0, 3.0));
        assert_eq!(c[7], Vector3::new(1.0, 2.0, 3.0));
    }
}
