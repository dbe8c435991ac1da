//! Front+back render (normals, depth, mask, face index) of the MakeHuman body (26,756
//! triangles) at 512², CPU and wgpu; plus the four-view strip on the CPU.

#[path = "../tests/common/mod.rs"]
mod common;

use econ_render::gpu::GpuRenderer;
use econ_render::{render_cpu, render_four_views, Camera, View, Viewpoint};

fn main() {
    divan::main();
}

#[divan::bench(args = [512, 1024])]
fn cpu_front_and_back(bencher: divan::Bencher, resolution: u32) {
    let mesh = common::human_in_crop();
    let camera = Camera::orthographic(resolution);
    bencher.bench(|| {
        let front = render_cpu(&mesh, &camera, View::Front);
        let back = render_cpu(&mesh, &camera, View::Back);
        divan::black_box((front, back))
    });
}

#[divan::bench(args = [512, 1024])]
fn wgpu_front_and_back(bencher: divan::Bencher, resolution: u32) {
    let Ok(gpu) = GpuRenderer::shared() else {
        eprintln!("no wgpu adapter: wgpu benchmark skipped");
        return;
    };
    let mesh = common::human_in_crop();
    let camera = Camera::orthographic(resolution);
    bencher.bench(|| {
        let front = gpu.render(&mesh, &camera, Viewpoint::Front).unwrap();
        let back = gpu.render(&mesh, &camera, Viewpoint::Back).unwrap();
        divan::black_box((front, back))
    });
}

#[divan::bench]
fn cpu_four_view_normals_512(bencher: divan::Bencher) {
    let mesh = common::human_in_crop();
    bencher.bench(|| divan::black_box(render_four_views(&mesh, 512)));
}
