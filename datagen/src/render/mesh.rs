//! Triangle meshes of the shapes the simulator uses, built procedurally.
//!
//! Unit shapes (sphere of radius 1, box of half-extent 1, cylinder of radius 1 and half-height 1
//! along +Z) are scaled by the instance transform; shapes that do not scale uniformly (capsules,
//! convex hulls, the cup) are built at their real size.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

/// One vertex: position and normal, in the mesh's own frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    /// Position, metres (or unit-shape units).
    pub position: [f32; 3],
    /// Unit normal.
    pub normal: [f32; 3],
}

/// An indexed triangle mesh.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertices.
    pub vertices: Vec<Vertex>,
    /// Triangles, counter-clockwise seen from outside.
    pub indices: Vec<u32>,
}

impl Mesh {
    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.indices.len() / 3
    }

    fn push(&mut self, position: Vec3, normal: Vec3) -> u32 {
        let index = u32::try_from(self.vertices.len()).expect("meshes stay small");
        self.vertices.push(Vertex {
            position: position.to_array(),
            normal: normal.normalize_or_zero().to_array(),
        });
        index
    }

    /// A UV sphere of radius 1.
    #[expect(
        clippy::cast_precision_loss,
        reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
    )]
    pub fn sphere(slices: u32, stacks: u32) -> Self {
        let mut mesh = Self::default();
        for stack in 0..=stacks {
            let phi = std::f32::consts::PI * stack as f32 / stacks as f32;
            for slice in 0..=slices {
                let theta = std::f32::consts::TAU * slice as f32 / slices as f32;
                let p = Vec3::new(phi.sin() * theta.cos(), phi.sin() * theta.sin(), phi.cos());
                mesh.push(p, p);
            }
        }
        let row = slices + 1;
        for stack in 0..stacks {
            for slice in 0..slices {
                let a = stack * row + slice;
                let b = a + row;
                if stack != 0 {
                    mesh.indices.extend([a, b, a + 1]);
                }
                if stack != stacks - 1 {
                    mesh.indices.extend([a + 1, b, b + 1]);
                }
            }
        }
        mesh
    }

    /// A box of half-extent 1 (from -1 to 1 on every axis), flat-shaded.
    pub fn cube() -> Self {
        let mut mesh = Self::default();
        for axis in 0..3 {
            for sign in [-1.0f32, 1.0] {
                let mut n = Vec3::ZERO;
                n[axis] = sign;
                let u = Vec3::from_array(std::array::from_fn(|i| {
                    if i == (axis + 1) % 3 { 1.0 } else { 0.0 }
                }));
                let v = n.cross(u);
                let corners = [-u - v, u - v, u + v, -u + v].map(|c| mesh.push(n + c, n));
                mesh.indices.extend([
                    corners[0], corners[1], corners[2], corners[0], corners[2], corners[3],
                ]);
            }
        }
        mesh
    }

    /// A closed cylinder of radius 1 from z = -1 to z = 1.
    #[expect(
        clippy::cast_precision_loss,
        reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
    )]
    pub fn cylinder(segments: u32) -> Self {
        let mut mesh = Self::default();
        let ring = |i: u32| {
            let t = std::f32::consts::TAU * i as f32 / segments as f32;
            Vec3::new(t.cos(), t.sin(), 0.0)
        };
        for i in 0..segments {
            let (p, q) = (ring(i), ring(i + 1));
            let a = mesh.push(p - Vec3::Z, p);
            let b = mesh.push(q - Vec3::Z, q);
            let c = mesh.push(q + Vec3::Z, q);
            let d = mesh.push(p + Vec3::Z, p);
            mesh.indices.extend([a, b, c, a, c, d]);
            for (z, flip) in [(1.0f32, false), (-1.0, true)] {
                let n = Vec3::Z * z;
                let centre = mesh.push(n, n);
                let e = mesh.push(p + n, n);
                let f = mesh.push(q + n, n);
                if flip {
                    mesh.indices.extend([centre, f, e]);
                } else {
                    mesh.indices.extend([centre, e, f]);
                }
            }
        }
        mesh
    }

    /// A capsule along Z: a cylinder of `radius` and `half_height` capped by hemispheres.
    pub fn capsule(radius: f32, half_height: f32, slices: u32, stacks: u32) -> Self {
        // Stretch a sphere with an even number of stacks: the upper half (equator included)
        // moves up by half_height, the lower half down; the band between them is the wall.
        let mut mesh = Self::sphere(slices, stacks & !1);
        for v in &mut mesh.vertices {
            let p = Vec3::from_array(v.position);
            let shift = if p.z >= 0.0 {
                half_height
            } else {
                -half_height
            };
            v.position = (p * radius + Vec3::Z * shift).to_array();
        }
        mesh
    }

    /// The convex hull of `points`, flat-shaded.
    pub fn convex_hull(points: &[Vec3]) -> Self {
        let (vertices, triangles) = rapier3d::parry::transformation::convex_hull(points);
        let mut mesh = Self::default();
        for [a, b, c] in triangles {
            let (pa, pb, pc) = (
                vertices[a as usize],
                vertices[b as usize],
                vertices[c as usize],
            );
            let n = (pb - pa).cross(pc - pa);
            for p in [pa, pb, pc] {
                let i = mesh.push(p, n);
                mesh.indices.push(i);
            }
        }
        mesh
    }

    /// An open, thin-walled cup: elliptical rim with semi-axes `rx`, `ry`, walls `thickness`
    /// thick, bottom at z = 0, rim at z = `height`.
    #[expect(
        clippy::cast_precision_loss,
        reason = "counts, sizes and loop indices here are far below 2^23, exact as floats"
    )]
    pub fn cup(rx: f32, ry: f32, height: f32, thickness: f32, segments: u32) -> Self {
        let mut mesh = Self::default();
        let point = |i: u32, inset: f32| {
            let t = std::f32::consts::TAU * i as f32 / segments as f32;
            Vec3::new((rx - inset) * t.cos(), (ry - inset) * t.sin(), 0.0)
        };
        let normal = |i: u32| {
            let t = std::f32::consts::TAU * i as f32 / segments as f32;
            Vec3::new(t.cos() / rx, t.sin() / ry, 0.0)
        };
        let top = Vec3::Z * height;
        let floor = Vec3::Z * thickness;
        for i in 0..segments {
            let (j, n0, n1) = (i + 1, normal(i), normal(i + 1));
            // Outer wall.
            let (a, b) = (point(i, 0.0), point(j, 0.0));
            let q = [
                mesh.push(a, n0),
                mesh.push(b, n1),
                mesh.push(b + top, n1),
                mesh.push(a + top, n0),
            ];
            mesh.indices.extend([q[0], q[1], q[2], q[0], q[2], q[3]]);
            // Inner wall (normals inwards).
            let (c, d) = (point(i, thickness), point(j, thickness));
            let q = [
                mesh.push(c + floor, -n0),
                mesh.push(d + floor, -n1),
                mesh.push(d + top, -n1),
                mesh.push(c + top, -n0),
            ];
            mesh.indices.extend([q[0], q[2], q[1], q[0], q[3], q[2]]);
            // Rim.
            let q = [
                mesh.push(a + top, Vec3::Z),
                mesh.push(b + top, Vec3::Z),
                mesh.push(d + top, Vec3::Z),
                mesh.push(c + top, Vec3::Z),
            ];
            mesh.indices.extend([q[0], q[1], q[2], q[0], q[2], q[3]]);
            // Outside bottom and inside floor.
            let (o, e, f) = (
                mesh.push(Vec3::ZERO, -Vec3::Z),
                mesh.push(a, -Vec3::Z),
                mesh.push(b, -Vec3::Z),
            );
            mesh.indices.extend([o, f, e]);
            let (o, e, f) = (
                mesh.push(floor, Vec3::Z),
                mesh.push(c + floor, Vec3::Z),
                mesh.push(d + floor, Vec3::Z),
            );
            mesh.indices.extend([o, e, f]);
        }
        mesh
    }

    /// A square in the z = 0 plane from -1 to 1, facing +Z.
    pub fn quad() -> Self {
        let mut mesh = Self::default();
        let c = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .map(|(x, y)| mesh.push(Vec3::new(x, y, 0.0), Vec3::Z));
        mesh.indices.extend([c[0], c[1], c[2], c[0], c[2], c[3]]);
        mesh
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meshes_are_well_formed() {
        for mesh in [
            Mesh::sphere(10, 8),
            Mesh::cube(),
            Mesh::cylinder(12),
            Mesh::capsule(0.5, 1.0, 10, 8),
            Mesh::cup(1.0, 1.3, 1.2, 0.05, 24),
            Mesh::quad(),
            Mesh::convex_hull(&[Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z, Vec3::ONE * 0.6]),
        ] {
            assert!(mesh.triangles() > 0);
            assert_eq!(mesh.indices.len() % 3, 0);
            assert!(
                mesh.indices
                    .iter()
                    .all(|&i| (i as usize) < mesh.vertices.len())
            );
            assert!(
                mesh.vertices
                    .iter()
                    .all(|v| v.position.iter().all(|c| c.is_finite()))
            );
        }
        assert_eq!(Mesh::cube().triangles(), 12);
        // A capsule reaches radius + half height along its axis.
        let capsule = Mesh::capsule(0.5, 1.0, 10, 8);
        let top = capsule
            .vertices
            .iter()
            .map(|v| v.position[2])
            .fold(f32::MIN, f32::max);
        assert!((top - 1.5).abs() < 1e-5, "{top}");
    }
}
