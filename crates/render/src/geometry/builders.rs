//! Builders for Mitsuba's analytic shapes, and the transforms of meshes.
//!
//! * `rectangle` — [`rectangle`]: the square [-1, 1]² in the local z = 0 plane, normal +z.
//!   Parameters: `to_world` (transform, default identity), `flip_normals` (bool, default false).
//!   Vertices `i` = 0..4 sit at (2·(i & 1) − 1, 2·(i >> 1) − 1, 0) with uv (i & 1, i >> 1), and
//!   the triangles are (1, 2, 0) and (1, 3, 2), as in Mitsuba's `rectangle.cpp`.
//! * `cube` — [`cube`]: the cube [-1, 1]³ as 24 vertices (4 per face, sharing the outward face
//!   normal) and 12 triangles; uvs as Mitsuba's `cube.cpp`. Parameters: `to_world`,
//!   `flip_normals` (as above).
//! * `disk` — [`disk`]: returns [`ShapeKind::Disk`]. Parameters: `to_world`, `flip_normals`.
//! * `sphere` — [`sphere`]: returns [`ShapeKind::Sphere`]. Parameters: `center` (point, default
//!   0), `radius` (float, default 1), `to_world` (default identity), `flip_normals`.
//! * obj/ply meshes: [`recompute_vertex_normals`] (when the file has no normals and
//!   `face_normals` is false), then [`transform_mesh`] by `to_world`.
//!
//! `flip_normals` is not applied here: set [`super::Shape::flip_normals`].

use super::{ShapeKind, TriangleMesh};
use crate::error::{Error, Result};
use crate::math::{Mat3, Mat4, Vec2, Vec3, Vec4};

/// Check that `m` is finite and affine (last row (0, 0, 0, 1)).
fn check_affine(m: &Mat4, what: &str) -> Result<()> {
    if !m.is_finite() {
        return Err(Error::msg(format!("{}: to_world contains NaN or infinite entries", what)));
    }
    if m.row(3) != Vec4::W {
        return Err(Error::msg(format!("{}: to_world must be affine (no projective part)", what)));
    }
    Ok(())
}

/// Check a mesh: finite data, attribute counts matching the vertex count, indices in range.
pub fn validate_mesh(mesh: &TriangleMesh) -> Result<()> {
    let nv = mesh.positions.len();
    if nv > u32::MAX as usize {
        return Err(Error::msg("mesh: too many vertices"));
    }
    if !mesh.normals.is_empty() && mesh.normals.len() != nv {
        return Err(Error::msg(format!("mesh: {} normals for {} vertices", mesh.normals.len(), nv)));
    }
    if !mesh.uvs.is_empty() && mesh.uvs.len() != nv {
        return Err(Error::msg(format!("mesh: {} uvs for {} vertices", mesh.uvs.len(), nv)));
    }
    if let Some(i) = mesh.positions.iter().position(|p| !p.is_finite()) {
        return Err(Error::msg(format!("mesh: vertex {} has a NaN or infinite position", i)));
    }
    if let Some(i) = mesh.normals.iter().position(|n| !n.is_finite()) {
        return Err(Error::msg(format!("mesh: vertex {} has a NaN or infinite normal", i)));
    }
    if let Some(i) = mesh.uvs.iter().position(|uv| !uv.is_finite()) {
        return Err(Error::msg(format!("mesh: vertex {} has a NaN or infinite uv", i)));
    }
    if let Some(i) = mesh.indices.iter().position(|t| t.iter().any(|&k| k as usize >= nv)) {
        return Err(Error::msg(format!(
            "mesh: triangle {} refers to vertex {:?} but there are {} vertices",
            i, mesh.indices[i], nv
        )));
    }
    Ok(())
}

/// Apply `to_world` to a mesh (normals by the inverse transpose); refuse NaN/inf data.
///
/// Positions go through the affine matrix; normals through the inverse transpose of its linear
/// part and are renormalised (zero normals stay zero: shading then falls back to the face
/// normal). The mesh is validated first (finite data, matching attribute counts, indices in
/// range) and the result must be finite. A singular matrix is refused when the mesh has normals.
pub fn transform_mesh(mesh: &mut TriangleMesh, to_world: &Mat4) -> Result<()> {
    check_affine(to_world, "mesh")?;
    validate_mesh(mesh)?;
    if *to_world == Mat4::IDENTITY {
        return Ok(());
    }
    let normal_m = if mesh.normals.is_empty() {
        Mat3::IDENTITY
    } else {
        let lin = Mat3::from_mat4(*to_world);
        let inv_t = lin.inverse().transpose();
        if !(lin.determinant() != 0.0) || !inv_t.is_finite() {
            return Err(Error::msg("mesh: to_world is singular, normals cannot be transformed"));
        }
        inv_t
    };
    for p in &mut mesh.positions {
        *p = to_world.transform_point3(*p);
    }
    if let Some(i) = mesh.positions.iter().position(|p| !p.is_finite()) {
        return Err(Error::msg(format!("mesh: vertex {} is not finite after to_world", i)));
    }
    for n in &mut mesh.normals {
        *n = super::mesh::robust_normalize(normal_m * *n).unwrap_or(Vec3::ZERO);
    }
    Ok(())
}

/// Mitsuba's `rectangle`: [-1, 1]² in z = 0 with normal +z, placed by `to_world`.
pub fn rectangle(to_world: &Mat4) -> Result<TriangleMesh> {
    check_affine(to_world, "rectangle")?;
    let mut mesh = TriangleMesh::default();
    for i in 0..4u32 {
        let (x, y) = ((i & 1) as f32, (i >> 1) as f32);
        mesh.positions.push(Vec3::new(2.0 * x - 1.0, 2.0 * y - 1.0, 0.0));
        mesh.normals.push(Vec3::Z);
        mesh.uvs.push(Vec2::new(x, y));
    }
    mesh.indices = vec![[1, 2, 0], [1, 3, 2]];
    transform_mesh(&mut mesh, to_world)
        .map_err(|e| Error { message: e.message.replacen("mesh", "rectangle", 1), ..e })?;
    Ok(mesh)
}

/// Mitsuba's `cube`: [-1, 1]³, 24 vertices with outward face normals, placed by `to_world`.
pub fn cube(to_world: &Mat4) -> Result<TriangleMesh> {
    check_affine(to_world, "cube")?;
    // Per face: outward normal and its four corners in Mitsuba's order (uvs (0,1) (1,1) (1,0)
    // (0,0)); triangles (0, 1, 2) and (3, 0, 2) of each quad.
    const FACES: [([f32; 3], [[f32; 3]; 4]); 6] = [
        ([0.0, -1.0, 0.0], [[1.0, -1.0, -1.0], [1.0, -1.0, 1.0], [-1.0, -1.0, 1.0], [-1.0, -1.0, -1.0]]),
        ([0.0, 1.0, 0.0], [[1.0, 1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, 1.0, 1.0], [1.0, 1.0, 1.0]]),
        ([1.0, 0.0, 0.0], [[1.0, -1.0, -1.0], [1.0, 1.0, -1.0], [1.0, 1.0, 1.0], [1.0, -1.0, 1.0]]),
        ([0.0, 0.0, 1.0], [[1.0, -1.0, 1.0], [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0], [-1.0, -1.0, 1.0]]),
        ([-1.0, 0.0, 0.0], [[-1.0, -1.0, 1.0], [-1.0, 1.0, 1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, -1.0]]),
        ([0.0, 0.0, -1.0], [[1.0, 1.0, -1.0], [1.0, -1.0, -1.0], [-1.0, -1.0, -1.0], [-1.0, 1.0, -1.0]]),
    ];
    const UVS: [[f32; 2]; 4] = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
    let mut mesh = TriangleMesh::default();
    for (f, (n, corners)) in FACES.iter().enumerate() {
        for (k, c) in corners.iter().enumerate() {
            mesh.positions.push(Vec3::from_array(*c));
            mesh.normals.push(Vec3::from_array(*n));
            mesh.uvs.push(Vec2::from_array(UVS[k]));
        }
        let v = 4 * f as u32;
        mesh.indices.push([v, v + 1, v + 2]);
        mesh.indices.push([v + 3, v, v + 2]);
    }
    transform_mesh(&mut mesh, to_world).map_err(|e| Error { message: e.message.replacen("mesh", "cube", 1), ..e })?;
    Ok(mesh)
}

/// Mitsuba's `disk`: the unit disk in local z = 0 (normal +z) placed by `to_world`.
/// Refuses non-finite, projective or degenerate (zero-area) transforms.
pub fn disk(to_world: &Mat4) -> Result<ShapeKind> {
    check_affine(to_world, "disk")?;
    let lin = Mat3::from_mat4(*to_world);
    let area_dir = lin.x_axis.cross(lin.y_axis);
    if !(area_dir.length_squared() > 0.0) || !(lin.determinant() != 0.0) {
        return Err(Error::msg("disk: to_world is singular (the disk has no area)"));
    }
    Ok(ShapeKind::Disk { to_world: *to_world })
}

/// Mitsuba's `sphere`: `to_world · translate(center) · scale(radius)` applied to the unit
/// sphere. Returns the shape and whether the transform mirrors (negative determinant, e.g. a
/// negative radius), in which case Mitsuba flips the normals: use
/// `Shape::flip_normals = flip_normals ^ mirrored`. The world radius is the length of the
/// transformed x axis (non-uniform scales are not meaningful for a sphere).
pub fn sphere(to_world: &Mat4, center: Vec3, radius: f32) -> Result<(ShapeKind, bool)> {
    check_affine(to_world, "sphere")?;
    if !center.is_finite() || !radius.is_finite() {
        return Err(Error::msg("sphere: center and radius must be finite"));
    }
    let m = *to_world * Mat4::from_translation(center) * Mat4::from_scale(Vec3::splat(radius));
    let c = m.transform_point3(Vec3::ZERO);
    let r = m.transform_vector3(Vec3::X).length();
    if !(r > 0.0) || !r.is_finite() || !c.is_finite() {
        return Err(Error::msg(format!("sphere: the radius must be positive (got {})", r)));
    }
    let mirrored = Mat3::from_mat4(m).determinant() < 0.0;
    Ok((ShapeKind::Sphere { center: c, radius: r }, mirrored))
}

/// The angle between two vectors, robust near 0 and π.
fn angle_between(a: Vec3, b: Vec3) -> f32 {
    a.cross(b).length().atan2(a.dot(b))
}

/// Smooth vertex normals as Mitsuba computes them for meshes without normals: the sum of the
/// adjacent face normals weighted by the face angle at the vertex (Thürmer & Wüthrich 1998),
/// normalised. Degenerate faces contribute nothing; vertices without valid faces get a zero
/// normal (shading then falls back to the face normal). Out-of-range triangles are skipped.
pub fn recompute_vertex_normals(mesh: &mut TriangleMesh) {
    let nv = mesh.positions.len();
    let mut acc = vec![Vec3::ZERO; nv];
    for t in &mesh.indices {
        if t.iter().any(|&k| k as usize >= nv) {
            continue;
        }
        let p = [mesh.positions[t[0] as usize], mesh.positions[t[1] as usize], mesh.positions[t[2] as usize]];
        let Some(n) = super::mesh::robust_normalize((p[1] - p[0]).cross(p[2] - p[0])) else { continue };
        for j in 0..3 {
            let a = p[(j + 1) % 3] - p[j];
            let b = p[(j + 2) % 3] - p[j];
            let w = angle_between(a, b);
            if w.is_finite() {
                acc[t[j] as usize] += n * w;
            }
        }
    }
    mesh.normals = acc.into_iter().map(|n| super::mesh::robust_normalize(n).unwrap_or(Vec3::ZERO)).collect();
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::*;
    use super::*;
    use crate::math::PI;

    #[test]
    fn rectangle_matches_mitsuba_layout() {
        let m = rectangle(&Mat4::IDENTITY).unwrap();
        assert_eq!(m.indices, vec![[1, 2, 0], [1, 3, 2]]);
        assert_eq!(m.positions[0], Vec3::new(-1.0, -1.0, 0.0));
        assert_eq!(m.positions[3], Vec3::new(1.0, 1.0, 0.0));
        assert_eq!(m.uvs[1], Vec2::new(1.0, 0.0));
        assert_eq!(m.uvs[2], Vec2::new(0.0, 1.0));
        // Winding gives +z face normals.
        for t in &m.indices {
            let p: Vec<Vec3> = t.iter().map(|&i| m.positions[i as usize]).collect();
            assert!((p[1] - p[0]).cross(p[2] - p[0]).normalize().dot(Vec3::Z) > 0.999);
        }
    }

    #[test]
    fn rectangle_with_to_world() {
        // Scale (2, 3), rotate about x by 90° (+z → -y), move to (1, 5, 0).
        let xf = Mat4::from_translation(Vec3::new(1.0, 5.0, 0.0))
            * Mat4::from_rotation_x(PI / 2.0)
            * Mat4::from_scale(Vec3::new(2.0, 3.0, 1.0));
        let shapes = vec![Shape::new(ShapeKind::Mesh(rectangle(&xf).unwrap()), 0, None, false)];
        assert!((shapes[0].area() - 24.0).abs() < 1e-4);
        let accel = Accel::new(&shapes).unwrap();
        // rotation_x(π/2): y → z, z → -y. Normal -y; the rectangle spans x ∈ [-1, 3], z ∈ [-3, 3].
        let ray = Ray::new(Vec3::new(2.0, -5.0, 1.5), Vec3::Y);
        let hit = accel.intersect(&ray).unwrap();
        assert!((hit.t - 10.0).abs() < 1e-4);
        let si = shapes[0].interaction(&ray, &hit, 0);
        assert!((si.ng + Vec3::Y).length() < 1e-5);
        assert!((si.sh.n + Vec3::Y).length() < 1e-5);
        assert!(si.wi.z > 0.9999);
        // uv: local x = (2 - 1)/2 = 0.5 → u = 0.75; local y = 1.5/3 = 0.5 → v = 0.75
        assert!((si.uv - Vec2::new(0.75, 0.75)).length() < 1e-5, "{:?}", si.uv);
        // dp/du along +x
        assert!((si.sh.s - Vec3::X).length() < 1e-5);
        assert!(accel.intersect(&Ray::new(Vec3::new(3.1, -5.0, 0.0), Vec3::Y)).is_none());
        assert!(accel.intersect(&Ray::new(Vec3::new(2.0, -5.0, 3.1), Vec3::Y)).is_none());
        let b = shapes[0].bbox();
        assert!((b.min - Vec3::new(-1.0, 5.0, -3.0)).length() < 1e-5);
        assert!((b.max - Vec3::new(3.0, 5.0, 3.0)).length() < 1e-5);
    }

    #[test]
    fn cube_from_every_axis() {
        let xf = Mat4::from_translation(Vec3::new(0.5, -1.0, 2.0)) * Mat4::from_scale(Vec3::new(1.0, 2.0, 3.0));
        let mesh = cube(&xf).unwrap();
        assert_eq!((mesh.positions.len(), mesh.indices.len()), (24, 12));
        let shapes = vec![Shape::new(ShapeKind::Mesh(mesh), 0, None, false)];
        assert!((shapes[0].area() - 2.0 * (2.0 * 4.0 + 4.0 * 6.0 + 2.0 * 6.0)).abs() < 1e-3);
        let accel = Accel::new(&shapes).unwrap();
        let c = Vec3::new(0.5, -1.0, 2.0);
        let half = Vec3::new(1.0, 2.0, 3.0);
        for axis in 0..3 {
            for sign in [-1.0f32, 1.0] {
                let mut dir = Vec3::ZERO;
                dir[axis] = sign;
                // From outside toward the centre, slightly off-centre.
                let off = Vec3::new(0.1, 0.2, 0.3) * (Vec3::ONE - dir.abs());
                let o = c + dir * 10.0 + off;
                let ray = Ray::new(o, -dir);
                let hit = accel.intersect(&ray).unwrap();
                assert!((hit.t - (10.0 - half[axis])).abs() < 1e-4, "axis {} sign {}", axis, sign);
                let si = shapes[0].interaction(&ray, &hit, 0);
                assert!((si.ng - dir).length() < 1e-5, "outward face normal");
                assert!((si.sh.n - dir).length() < 1e-5, "outward shading normal");
                assert!(si.wi.z > 0.9999);
                assert!(si.uv.x >= 0.0 && si.uv.x <= 1.0 && si.uv.y >= 0.0 && si.uv.y <= 1.0);
                // From the centre outward: the same face from inside.
                let ray = Ray::new(c + off, dir);
                let hit = accel.intersect(&ray).unwrap();
                assert!((hit.t - half[axis]).abs() < 1e-4);
                let si = shapes[0].interaction(&ray, &hit, 0);
                assert!((si.ng - dir).length() < 1e-5);
                assert!(si.wi.z < -0.9999);
            }
        }
    }

    #[test]
    fn cube_uvs_follow_mitsuba() {
        let m = cube(&Mat4::IDENTITY).unwrap();
        // Face 0 (-y): vertex 0 = (1, -1, -1) uv (0, 1); vertex 2 = (-1, -1, 1) uv (1, 0)
        assert_eq!(m.positions[0], Vec3::new(1.0, -1.0, -1.0));
        assert_eq!(m.uvs[0], Vec2::new(0.0, 1.0));
        assert_eq!(m.positions[2], Vec3::new(-1.0, -1.0, 1.0));
        assert_eq!(m.uvs[2], Vec2::new(1.0, 0.0));
        assert_eq!(m.indices[1], [3, 0, 2]);
        assert_eq!(m.positions[23], Vec3::new(-1.0, 1.0, -1.0));
        assert_eq!(m.normals[23], -Vec3::Z);
    }

    #[test]
    fn transform_mesh_normals_use_inverse_transpose() {
        // A plane x + y = const sheared: normals must stay perpendicular to the surface.
        let mut mesh = TriangleMesh {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::Y],
            normals: vec![Vec3::Z; 3],
            uvs: vec![],
            indices: vec![[0, 1, 2]],
        };
        let m =
            Mat4::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.7, -0.4, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        // Shear z into x and y (z axis → (0.7, -0.4, 2)): the plane z = 0 is unchanged, normal +z.
        transform_mesh(&mut mesh, &m).unwrap();
        for n in &mesh.normals {
            assert!((*n - Vec3::Z).length() < 1e-6);
        }
        // Now a shear of x into z: the plane tilts; the normal must stay perpendicular.
        let m =
            Mat4::from_cols_array(&[1.0, 0.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        transform_mesh(&mut mesh, &m).unwrap();
        let e1 = mesh.positions[1] - mesh.positions[0];
        let e2 = mesh.positions[2] - mesh.positions[0];
        for n in &mesh.normals {
            assert!((n.length() - 1.0).abs() < 1e-6);
            assert!(n.dot(e1).abs() < 1e-6 && n.dot(e2).abs() < 1e-6);
        }
    }

    #[test]
    fn transform_mesh_refuses_bad_data() {
        let good = TriangleMesh {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::Y],
            indices: vec![[0, 1, 2]],
            ..Default::default()
        };
        let mut m = good.clone();
        m.indices.push([0, 1, 3]);
        assert!(transform_mesh(&mut m, &Mat4::IDENTITY).is_err());
        let mut m = good.clone();
        m.positions[1].y = f32::NAN;
        assert!(transform_mesh(&mut m, &Mat4::IDENTITY).is_err());
        let mut m = good.clone();
        m.normals = vec![Vec3::Z; 2];
        assert!(transform_mesh(&mut m, &Mat4::IDENTITY).is_err());
        let mut m = good.clone();
        assert!(transform_mesh(&mut m, &Mat4::from_scale(Vec3::splat(f32::INFINITY))).is_err());
        let mut m = good.clone();
        assert!(transform_mesh(
            &mut m,
            &(Mat4::from_scale(Vec3::splat(1e30)) * Mat4::from_translation(Vec3::splat(1e30)))
        )
        .is_err());
        let mut m = good.clone();
        m.normals = vec![Vec3::Z; 3];
        assert!(transform_mesh(&mut m, &Mat4::from_scale(Vec3::new(1.0, 1.0, 0.0))).is_err());
        // Without normals a flattening transform is fine.
        let mut m = good.clone();
        assert!(transform_mesh(&mut m, &Mat4::from_scale(Vec3::new(1.0, 1.0, 0.0))).is_ok());
        // Shape validation catches the same in Accel::new.
        let mut bad = good.clone();
        bad.indices.push([7, 0, 1]);
        let shapes = vec![Shape::new(ShapeKind::Mesh(bad), 0, None, false)];
        let e = Accel::new(&shapes).err().unwrap();
        assert!(e.message.contains("shape 0"), "{}", e);
    }

    #[test]
    fn sphere_builder_follows_mitsuba() {
        let xf = Mat4::from_translation(Vec3::new(1.0, 0.0, 0.0)) * Mat4::from_scale(Vec3::splat(2.0));
        let (k, mirrored) = sphere(&xf, Vec3::new(0.0, 1.0, 0.0), 1.5).unwrap();
        match k {
            ShapeKind::Sphere { center, radius } => {
                assert!((center - Vec3::new(1.0, 2.0, 0.0)).length() < 1e-6);
                assert!((radius - 3.0).abs() < 1e-6);
            }
            _ => panic!("not a sphere"),
        }
        assert!(!mirrored);
        assert!(sphere(&Mat4::IDENTITY, Vec3::ZERO, -1.0).unwrap().1);
        assert!(sphere(&Mat4::IDENTITY, Vec3::ZERO, 0.0).is_err());
        assert!(sphere(&Mat4::IDENTITY, Vec3::ZERO, f32::NAN).is_err());
    }

    #[test]
    fn vertex_normals_are_angle_weighted() {
        // A vertex shared by a face in z = 0 (angle 90°) and one in x = 0 (angle 45°).
        let mut m = TriangleMesh {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::new(0.0, 1.0, -1.0), Vec3::new(0.0, 0.0, -1.0)],
            indices: vec![[0, 1, 2], [0, 3, 2]],
            ..Default::default()
        };
        // Face 2: (0,1,-1) - 0 and (0,1,0) - 0 : normal = cross((0,1,-1), (0,1,0)) = (1, 0, 0)
        recompute_vertex_normals(&mut m);
        let w1 = PI / 2.0;
        let w2 = PI / 4.0;
        let expect = (Vec3::Z * w1 + Vec3::X * w2).normalize();
        assert!((m.normals[0] - expect).length() < 1e-5, "{:?}", m.normals[0]);
        assert!((m.normals[1] - Vec3::Z).length() < 1e-6);
        assert_eq!(m.normals[4], Vec3::ZERO, "unreferenced vertex");
    }

    #[test]
    fn cube_sampling_is_consistent() {
        let shape = Shape::new(ShapeKind::Mesh(cube(&Mat4::from_rotation_z(0.3)).unwrap()), 0, None, false);
        // From outside (back faces are reachable by area sampling: sum over every hit).
        check_direction_sampling(&shape, Vec3::new(2.5, 1.0, 0.7), 200_000, true);
        // From inside.
        check_direction_sampling(&shape, Vec3::new(0.2, -0.3, 0.4), 100_000, true);
    }

    #[test]
    fn sample_direction_chi2_cube_outside() {
        let shape = Shape::new(ShapeKind::Mesh(cube(&Mat4::from_rotation_z(0.3)).unwrap()), 0, None, false);
        chi2_direction_sampling(&shape, Vec3::new(2.5, 1.0, 0.7), true);
    }
}
