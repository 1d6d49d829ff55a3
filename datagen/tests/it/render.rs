//! The renderer draws what it is told, where the camera says.

use std::sync::Arc;

use glam::{Mat4, Quat, Vec3};
use phasebench_datagen::render::{
    Instance, Light, Material, Mesh, Pattern, RenderScene, Renderer, Shot, Surface, project,
};
use phasebench_dataset::Camera;

fn look_at(eye: Vec3, target: Vec3, size: u32) -> Camera {
    phasebench_datagen::cameras::look_at(eye, target, 0.0, 0.9, size, size)
}

fn scene() -> RenderScene {
    let floor = Arc::new(Mesh::quad());
    let sphere = Arc::new(Mesh::sphere(16, 12));
    let cube = Arc::new(Mesh::cube());
    RenderScene {
        floor: Surface {
            pattern: Pattern::Checker,
            color_a: [0.8, 0.8, 0.8],
            color_b: [0.2, 0.3, 0.6],
            scale: 0.25,
        },
        background: Surface {
            pattern: Pattern::Stripes,
            color_a: [0.9, 0.7, 0.5],
            color_b: [0.5, 0.4, 0.3],
            scale: 0.5,
        },
        light: Light {
            direction: [0.3, -0.5, 1.0],
            color: [1.0, 1.0, 1.0],
            intensity: 0.8,
            ambient: [0.3, 0.3, 0.3],
        },
        sky: [0.1, 0.1, 0.1],
        instances: vec![
            Instance {
                mesh: floor.clone(),
                transform: Mat4::from_scale(Vec3::new(3.0, 3.0, 1.0)),
                material: Material::Floor,
            },
            Instance {
                mesh: cube.clone(),
                transform: Mat4::from_scale_rotation_translation(
                    Vec3::new(5.0, 5.0, 3.0),
                    Quat::IDENTITY,
                    Vec3::new(0.0, 0.0, 2.9),
                ),
                material: Material::Background,
            },
            Instance {
                mesh: cube,
                transform: Mat4::from_scale_rotation_translation(
                    Vec3::splat(0.15),
                    Quat::from_rotation_z(0.5),
                    Vec3::new(0.3, 0.0, 0.15),
                ),
                material: Material::Color([0.9, 0.1, 0.1, 1.0]),
            },
            Instance {
                mesh: sphere.clone(),
                transform: Mat4::from_scale_rotation_translation(
                    Vec3::splat(0.2),
                    Quat::IDENTITY,
                    Vec3::new(-0.3, 0.2, 0.2),
                ),
                material: Material::Color([0.1, 0.8, 0.2, 1.0]),
            },
            Instance {
                mesh: sphere,
                transform: Mat4::from_scale_rotation_translation(
                    Vec3::splat(0.25),
                    Quat::IDENTITY,
                    Vec3::new(0.0, -0.4, 0.25),
                ),
                material: Material::Color([0.2, 0.4, 1.0, 0.4]),
            },
        ],
    }
}

#[test]
#[expect(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    reason = "the projected point lies inside the image (asserted)"
)]
fn renders_the_scene_from_several_cameras() {
    let size = 64;
    let mut renderer = Renderer::new(size, size, 4).expect("an adapter (llvmpipe on CPU machines)");
    let scene = scene();
    let cameras = [
        look_at(Vec3::new(2.0, -2.0, 1.5), Vec3::ZERO, size),
        look_at(Vec3::new(-2.0, -1.0, 1.0), Vec3::ZERO, size),
        look_at(Vec3::new(0.0, 0.01, 3.0), Vec3::ZERO, size),
    ];
    let shots: Vec<Shot<'_>> = cameras
        .iter()
        .map(|camera| Shot {
            scene: &scene,
            camera,
        })
        .collect();
    let images = renderer.render(&shots).unwrap();
    assert_eq!(images.len(), 3);
    for image in &images {
        assert_eq!(image.len(), (size * size * 3) as usize);
    }
    if let Ok(dir) = std::env::var("PHASEBENCH_DEBUG_DIR") {
        for (i, image) in images.iter().enumerate() {
            let png = phasebench_dataset::image::encode_png(image, size, size).unwrap();
            std::fs::write(format!("{dir}/render-{i}.png"), png).unwrap();
        }
    }
    assert!(images[0] != images[1], "views differ");
    assert!(images[0].iter().any(|&v| v > 0), "something is drawn");
    // Deterministic: rendering again gives the same pixels.
    assert!(renderer.render(&shots).unwrap() == images, "deterministic");
    // Each camera shows the red cube (top face centre at (0.3, 0, 0.3)) where it projects.
    for (camera, image) in cameras.iter().zip(&images) {
        let (u, v, depth) = project(camera, Vec3::new(0.3, 0.0, 0.3));
        assert!(depth > 0.0);
        let i = ((v as usize) * size as usize + u as usize) * 3;
        let [r, g, b] = [image[i], image[i + 1], image[i + 2]];
        assert!(
            r > 2 * g.max(b) && r > 60,
            "pixel ({u}, {v}) is {r},{g},{b}, not the red cube"
        );
    }
}
