//! Exact ray casting of a triangle mesh seen wholly in front of the camera, triangle by
//! triangle: each triangle is tested only against the camera rays of the pixels its projection
//! covers, so a frame costs about (triangles + covered pixels) rather than pixels × BVH depth.
//!
//! The camera ray of pixel (u, v) is `d = ((u − cx)/fx, (v − cy)/fy, 1)` from the optical
//! centre. It passes through triangle abc (camera frame) iff the triple products d·(a×b),
//! d·(b×c), d·(c×a) share a sign (edges included, so no ray slips between neighbours); its
//! depth along the optical axis is t = n·a / n·d with n = (b − a) × (c − a). That is the
//! same intersection a ray cast computes, so depths agree with parry's to rounding.
//!
//! A closed mesh (parry's half-edge topology present, every edge with a twin) seen from outside
//! its bounding box is first hit on a face turned towards the camera, so the others are skipped.

use super::Intrinsics;
use crate::math::{Iso3, Pt3, Vec3};
use rapier3d::parry::shape::TriMesh;

/// Nearest depth (m) a mesh vertex may have for this path; nearer meshes use the BVH ray cast.
const NEAR: f32 = 1e-3;

/// One triangle in the camera frame, ready for per-pixel tests.
struct Tri {
    /// a×b, b×c, c×a.
    c: [Vec3; 3],
    /// (b − a) × (c − a) and n·a.
    n: Vec3,
    na: f32,
    /// Pixel rectangle [u0, u1] × [v0, v1], inclusive.
    rect: [u32; 4],
}

/// +1 for a closed outward mesh, −1 for a closed inward one, `None` when it is not closed (or
/// has no half-edge topology).
fn closed_orientation(mesh: &TriMesh) -> Option<f32> {
    let topo = mesh.topology()?;
    if topo.half_edges.iter().any(|e| e.twin == u32::MAX) {
        return None;
    }
    let v = mesh.vertices();
    let vol: f32 = mesh
        .indices()
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| v[i as usize]);
            a.dot(b.cross(c))
        })
        .sum();
    (vol != 0.0).then_some(vol.signum())
}

/// A mesh prepared for one frame: its visible triangles, bucketed by bands of rows.
pub(crate) struct MeshRaster {
    tris: Vec<Tri>,
    /// Triangle indices per band of `band_rows` rows.
    bands: Vec<Vec<u32>>,
    band_rows: usize,
}

impl MeshRaster {
    /// Projects `mesh` posed at `t_cam_shape`; `None` when a vertex lies behind the near
    /// plane (the caller ray casts through the BVH instead).
    pub fn prepare(
        mesh: &TriMesh,
        t_cam_shape: &Iso3,
        k: &Intrinsics,
        max_range: f32,
        band_rows: usize,
    ) -> Option<MeshRaster> {
        let cam: Vec<Vec3> = mesh
            .vertices()
            .iter()
            .map(|p| (t_cam_shape * Pt3::new(p.x, p.y, p.z)).coords)
            .collect();
        if cam.iter().any(|p| p.z.is_nan() || p.z <= NEAR) {
            return None;
        }
        let px: Vec<(f32, f32)> = cam
            .iter()
            .map(|p| (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy))
            .collect();
        let (w, h) = (k.width as f32, k.height as f32);
        let eye = t_cam_shape.inverse_transform_point(&Pt3::origin());
        let aabb = mesh.local_aabb();
        let outside = (0..3).any(|i| eye[i] < aabb.mins[i] || eye[i] > aabb.maxs[i]);
        let facing = if outside {
            closed_orientation(mesh)
        } else {
            None
        };
        let n_bands = (k.height as usize).div_ceil(band_rows);
        let mut out = MeshRaster {
            tris: Vec::new(),
            bands: vec![Vec::new(); n_bands],
            band_rows,
        };
        for t in mesh.indices() {
            let [i, j, l] = t.map(|x| x as usize);
            let (a, b, c) = (cam[i], cam[j], cam[l]);
            if a.z.min(b.z).min(c.z) >= max_range {
                continue;
            }
            let (pa, pb, pc) = (px[i], px[j], px[l]);
            let (u_lo, u_hi) = (pa.0.min(pb.0).min(pc.0), pa.0.max(pb.0).max(pc.0));
            let (v_lo, v_hi) = (pa.1.min(pb.1).min(pc.1), pa.1.max(pb.1).max(pc.1));
            if u_hi < -1.0 || v_hi < -1.0 || u_lo > w || v_lo > h {
                continue;
            }
            let n = (b - a).cross(&(c - a));
            let na = n.dot(&a);
            if n.norm_squared() == 0.0 || facing.is_some_and(|s| s * na >= 0.0) {
                continue; // degenerate, or turned away from the camera on a closed mesh
            }
            // Pixel centres at integer coordinates: those within the projected bounds, with
            // a margin far above the projection's rounding.
            const SLACK: f32 = 1e-3;
            let (u0, u1) = (
                (u_lo - SLACK).ceil().max(0.0),
                (u_hi + SLACK).floor().min(w - 1.0),
            );
            let (r0, r1) = (
                (v_lo - SLACK).ceil().max(0.0),
                (v_hi + SLACK).floor().min(h - 1.0),
            );
            if u0 > u1 || r0 > r1 {
                continue; // covers no pixel centre
            }
            let rect = [u0 as u32, u1 as u32, r0 as u32, r1 as u32];
            let idx = out.tris.len() as u32;
            for band in rect[2] as usize / band_rows..=rect[3] as usize / band_rows {
                out.bands[band].push(idx);
            }
            out.tris.push(Tri {
                c: [a.cross(&b), b.cross(&c), c.cross(&a)],
                n,
                na,
                rect,
            });
        }
        Some(out)
    }

    /// Casts the rows `v0..v1` (buffers hold whole rows from `v0`), keeping the nearest hit
    /// below each pixel's current depth; returns nothing, writes `depth`, `id`, `cos`.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &self,
        k: &Intrinsics,
        v0: usize,
        v1: usize,
        shape_id: u32,
        depth: &mut [f32],
        id: &mut [u32],
        cos: &mut [f32],
    ) {
        let w = k.width as usize;
        let (ifx, ify) = (1.0 / k.fx, 1.0 / k.fy);
        let first = v0 / self.band_rows;
        let last = (v1.max(v0 + 1) - 1) / self.band_rows;
        let whole = first == 0 && last + 1 >= self.bands.len();
        let mut cast = |t: &Tri| {
            let (lo, hi) = (
                (t.rect[2] as usize).max(v0),
                (t.rect[3] as usize + 1).min(v1),
            );
            for v in lo..hi {
                let y = (v as f32 - k.cy) * ify;
                let row = (v - v0) * w;
                // Along a row each triple product d·c is linear in x: c.x x + (c.y y + c.z).
                let base = t.c.map(|c| c.y * y + c.z);
                let n_base = t.n.y * y + t.n.z;
                for u in t.rect[0] as usize..=t.rect[1] as usize {
                    let x = (u as f32 - k.cx) * ifx;
                    let s0 = t.c[0].x * x + base[0];
                    let s1 = t.c[1].x * x + base[1];
                    let s2 = t.c[2].x * x + base[2];
                    let inside = (s0 >= 0.0 && s1 >= 0.0 && s2 >= 0.0)
                        || (s0 <= 0.0 && s1 <= 0.0 && s2 <= 0.0);
                    if !inside {
                        continue;
                    }
                    let nd = t.n.x * x + n_base;
                    if nd == 0.0 {
                        continue;
                    }
                    let z = t.na / nd;
                    let i = row + u;
                    if z > 0.0 && z < depth[i] {
                        let d = Vec3::new(x, y, 1.0);
                        depth[i] = z;
                        id[i] = shape_id;
                        cos[i] = (nd.abs() / (t.n.norm() * d.norm())).min(1.0);
                    }
                }
            }
        };
        if whole {
            self.tris.iter().for_each(&mut cast);
        } else {
            for b in first..=last.min(self.bands.len() - 1) {
                for &ti in &self.bands[b] {
                    cast(&self.tris[ti as usize]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::camera::{Intrinsics, RenderScene, NO_HIT};
    use crate::math::{Iso3, Vec3};
    use crate::rng::Rng;
    use rapier3d::parry::math::Vector;
    use rapier3d::parry::shape::SharedShape;

    /// A bumpy closed sphere of `n`² × 2 triangles (radius 3–4 cm), outward.
    fn bumpy(n: usize, rng: &mut Rng) -> SharedShape {
        let mut v = vec![Vector::new(0.0, 0.0, -0.035)];
        for i in 1..n {
            let th = std::f32::consts::PI * i as f32 / n as f32;
            for j in 0..n {
                let ph = std::f32::consts::TAU * j as f32 / n as f32;
                let r = rng.range(0.03, 0.04);
                v.push(Vector::new(
                    r * th.sin() * ph.cos(),
                    r * th.sin() * ph.sin(),
                    -r * th.cos(),
                ));
            }
        }
        v.push(Vector::new(0.0, 0.0, 0.035));
        let ring = |i: usize, j: usize| (1 + (i - 1) * n + j % n) as u32;
        let top = (v.len() - 1) as u32;
        let mut t = Vec::new();
        for j in 0..n {
            t.push([0, ring(1, j + 1), ring(1, j)]);
            t.push([top, ring(n - 1, j), ring(n - 1, j + 1)]);
            for i in 1..n - 1 {
                t.push([ring(i, j), ring(i, j + 1), ring(i + 1, j + 1)]);
                t.push([ring(i, j), ring(i + 1, j + 1), ring(i + 1, j)]);
            }
        }
        SharedShape::trimesh(v, t).unwrap()
    }

    pub(super) fn bumpy_pub(n: usize) -> SharedShape {
        bumpy(n, &mut Rng::new(2))
    }

    #[test]
    fn triangle_casting_matches_the_bvh_ray_cast() {
        let mut rng = Rng::new(5);
        let k = Intrinsics::default();
        for trial in 0..4 {
            let shapes: Vec<_> = (0..3)
                .map(|i| {
                    let p = Vec3::new(
                        rng.range(-0.08, 0.08),
                        rng.range(-0.06, 0.06),
                        rng.range(0.25, 0.6),
                    );
                    let r = Vec3::new(
                        rng.range(-3.0, 3.0),
                        rng.range(-3.0, 3.0),
                        rng.range(-3.0, 3.0),
                    );
                    (Iso3::new(p, r), bumpy(30, &mut rng), i + 1)
                })
                .collect();
            let fast = RenderScene::from_shapes(shapes.clone())
                .unwrap()
                .with_threads(1 + trial % 2);
            let mut slow = RenderScene::from_shapes(shapes).unwrap();
            slow.fast_paths = false;
            let (a, b) = (
                fast.render(&k, &Iso3::identity(), 2.0).unwrap(),
                slow.render(&k, &Iso3::identity(), 2.0).unwrap(),
            );
            let hits = a.id.iter().filter(|&&i| i != NO_HIT).count();
            assert!(hits > 5000, "{hits}");
            let (mut differ, mut edges) = (0, 0);
            for i in 0..a.depth.len() {
                if a.id[i] == b.id[i] && a.id[i] != NO_HIT {
                    assert!(
                        (a.depth[i] - b.depth[i]).abs() < 2e-5,
                        "pixel {i}: {} vs {}",
                        a.depth[i],
                        b.depth[i]
                    );
                    if (a.cos[i] - b.cos[i]).abs() > 1e-3 {
                        edges += 1; // on an edge between two faces: either face's normal
                    }
                } else if a.id[i] != b.id[i] {
                    differ += 1; // a ray grazing a silhouette edge
                }
            }
            assert!(differ * 1000 < hits, "{differ} of {hits} pixels differ");
            assert!(
                edges * 1000 < hits,
                "{edges} of {hits} pixels with another normal"
            );
        }
    }

    #[test]
    fn a_mesh_reaching_behind_the_camera_is_cast_through_its_bvh() {
        let mesh = bumpy(12, &mut Rng::new(1));
        let pose = Iso3::translation(0.0, 0.0, 0.02); // around the camera
        let m = mesh.as_trimesh().unwrap();
        assert!(super::MeshRaster::prepare(m, &pose, &Intrinsics::default(), 2.0, 8).is_none());
        let img = RenderScene::from_shapes([(pose, mesh, 1)])
            .unwrap()
            .render(&Intrinsics::default(), &Iso3::identity(), 2.0)
            .unwrap();
        assert!(
            img.id.iter().all(|&i| i == 1),
            "the camera sits inside: every ray leaves the mesh"
        );
    }
}

#[cfg(test)]
mod timing {
    #[test]
    #[ignore]
    fn prepare_and_render_times() {
        use super::MeshRaster;
        use crate::camera::Intrinsics;
        use crate::math::Iso3;
        let mesh = super::tests::bumpy_pub(50);
        let m0 = mesh.as_trimesh().unwrap();
        let flags = rapier3d::parry::shape::TriMeshFlags::HALF_EDGE_TOPOLOGY;
        let m = &rapier3d::parry::shape::TriMesh::with_flags(
            m0.vertices().to_vec(),
            m0.indices().to_vec(),
            flags,
        )
        .unwrap();
        eprintln!("closed: {:?}", super::closed_orientation(m));
        let k = Intrinsics::default();
        let pose = Iso3::translation(0.0, 0.0, 0.5);
        let t0 = std::time::Instant::now();
        let mut r = None;
        for _ in 0..100 {
            r = MeshRaster::prepare(m, &pose, &k, 2.0, 8);
        }
        let t1 = t0.elapsed().as_secs_f64() / 100.0;
        let r = r.unwrap();
        let (mut d, mut id, mut c) = (
            vec![2.0f32; k.pixels()],
            vec![0u32; k.pixels()],
            vec![0f32; k.pixels()],
        );
        let t0 = std::time::Instant::now();
        for _ in 0..100 {
            d.fill(2.0);
            r.render(&k, 0, 480, 1, &mut d, &mut id, &mut c);
        }
        let t2 = t0.elapsed().as_secs_f64() / 100.0;
        let tests: usize = r
            .tris
            .iter()
            .map(|t| ((t.rect[1] - t.rect[0] + 1) * (t.rect[3] - t.rect[2] + 1)) as usize)
            .sum();
        eprintln!(
            "prepare {:.3} ms, render {:.3} ms, {} tris, {tests} pixel tests",
            t1 * 1e3,
            t2 * 1e3,
            r.tris.len()
        );
    }
}
