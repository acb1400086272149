//! End to end through the camera's public API: render → noise → capture files → load →
//! deproject into the world, and the points land on the rendered surfaces.

use rapier3d::parry::shape::SharedShape;
use ssgrasp::camera::capture_io::write_captures;
use ssgrasp::camera::{deproject_world, Captures, Intrinsics, NoiseModel, RenderScene};
use ssgrasp::math::{Iso3, Vec3};
use ssgrasp::rng::Rng;

#[test]
fn render_save_load_deproject() {
    // Table top at z = 0, a 4 cm cube on it, camera 0.5 m above looking straight down.
    let scene = RenderScene::from_shapes([
        (
            Iso3::translation(0.0, 0.0, -0.02),
            SharedShape::cuboid(0.4, 0.4, 0.02),
            0,
        ),
        (
            Iso3::translation(0.02, 0.0, 0.02),
            SharedShape::cuboid(0.02, 0.02, 0.02),
            1,
        ),
    ])
    .unwrap()
    .with_threads(2);
    let k = Intrinsics::default();
    let t_world_cam = Iso3::new(
        Vec3::new(0.0, 0.0, 0.5),
        Vec3::new(std::f32::consts::PI, 0.0, 0.0),
    );
    let mut img = scene.render(&k, &t_world_cam, 1.0).unwrap();
    NoiseModel::d435().apply(&mut img, &mut Rng::new(1));
    let ids = img.id.clone();
    let frame = img.into_frame(t_world_cam, 1.5, vec![0.0; 7]);

    let dir = std::env::temp_dir().join(format!("ssgrasp-camera-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_captures(&dir, std::slice::from_ref(&frame)).unwrap();
    let loaded = Captures::load(&dir).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(loaded.frames.len(), 1);
    let back = &loaded.frames[0];
    assert_eq!(back.timestamp, 1.5);

    let cloud = deproject_world(back);
    let (mut table, mut cube) = (0, 0);
    for (p, id) in cloud.points.iter().zip(&ids) {
        let Some(p) = p else { continue };
        // Noise σ ≈ 1 mm at 0.5 m plus 0.5 mm quantisation: well within 6 mm.
        match id {
            0 => {
                assert!(p.z.abs() < 0.006, "table point {p:?}");
                table += 1;
            }
            1 => {
                assert!(
                    (p.z - 0.04).abs() < 0.006 && (p.x - 0.02).abs() < 0.021,
                    "cube point {p:?}"
                );
                cube += 1;
            }
            _ => panic!("unexpected id {id}"),
        }
    }
    assert!(
        table > 100_000 && cube > 1_000,
        "table {table}, cube {cube}"
    );
}
