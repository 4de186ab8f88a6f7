//! `printmesh bench`: the benchmark harness. Each benchmark runs once to warm up, then `reps`
//! times; the table gives the median, throughput and the peak resident memory while that
//! benchmark ran (Linux VmHWM, reset before each), and ratios against the baseline measured in
//! the same run.

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, DeviceKind, Distribution, Tensor};
use clap::Args;
use printmesh::loss::chamfer;
use printmesh::mesh::intersect::self_intersections;
use printmesh::metrics::{OrientedPoints, compare};
use printmesh::model::{DecoderTopology, UNet3dConfig};
use printmesh::phantom::OrganPhantom;
use printmesh::phantom::{PhantomOptions, generate};
use printmesh::reconstruct::{Model, defaults::default_weights};
use printmesh::surface::{LabelSpec, extract};
use printmesh::template::{Organ, Template};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct BenchArgs {
    /// Repetitions per benchmark (after one warm-up run).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=100))]
    reps: u32,
    /// Also run the network benchmarks on wgpu (needs a GPU adapter; lavapipe counts).
    #[arg(long)]
    wgpu: bool,
    /// Skip the 128³ U-Net (minutes on a small CPU).
    #[arg(long)]
    quick: bool,
    /// Also write the table as markdown to this file.
    #[arg(short, long, value_name = "FILE.md")]
    output: Option<PathBuf>,
    /// Replace an existing output file.
    #[arg(long)]
    force: bool,
}

struct Row {
    name: String,
    median_s: f64,
    throughput: String,
    peak_mib: f64,
}

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

/// Starts a new peak-RSS measurement: writing 5 to clear_refs resets VmHWM to the current
/// resident size (Linux ≥ 4.0; elsewhere the peak stays the process's so far).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Median seconds of `reps` runs of `f` after one warm-up; the peak RSS is reset first.
fn time(reps: u32, mut f: impl FnMut()) -> f64 {
    reset_peak_rss();
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn add(rows: &mut Vec<Row>, name: String, s: f64, throughput: String) {
    let row = Row {
        name,
        median_s: s,
        throughput,
        peak_mib: peak_rss_mib(),
    };
    println!(
        "{:<44} {:>10.4} s  {:<28} peak {:>7.0} MiB",
        row.name, row.median_s, row.throughput, row.peak_mib
    );
    rows.push(row);
}

/// The network benchmarks on one device: U-Net forward per grid side, decoder per stage count.
fn network(
    rows: &mut Vec<Row>,
    reps: u32,
    name: &str,
    device: &Device,
    heart: &[u8],
    sides: &[usize],
    flops: f64,
) -> Result<(), String> {
    let model = Model::from_bytes(heart, device).map_err(|e| e.to_string())?;
    for &n in sides {
        let x = Tensor::<5>::random([1, 1, n, n, n], Distribution::Normal(0.0, 1.0), device);
        let s = time(reps, || {
            let _ = model.net.unet.forward(x.clone()).logits.into_data();
        });
        let voxels = (n * n * n) as f64;
        add(
            rows,
            format!("U-Net forward {n}³ ({name})"),
            s,
            format!(
                "{:.2} Mvox/s, {:.2} GFLOP/s",
                voxels / s / 1e6,
                voxels * flops / s / 1e9
            ),
        );
    }
    // Decoder stages on the 32³ features of the shipped model.
    let x = Tensor::<5>::random([1, 1, 32, 32, 32], Distribution::Normal(0.0, 1.0), device);
    let out = model.net.unet.forward(x);
    let v0 = model.topology.initial_vertices(device);
    for stages in 1..=model.net.decoder.stages.len() {
        let topo = DecoderTopology {
            stages: model.topology.stages[..stages].to_vec(),
        };
        let mut decoder = model.net.decoder.clone();
        decoder.stages.truncate(stages);
        let s = time(reps, || {
            let out = decoder.forward(&out.features, v0.clone(), &topo);
            let _ = out.vertices.last().expect("a stage").clone().into_data();
        });
        let verts = topo.stages[stages - 1].num_vertices();
        add(
            rows,
            format!("decoder stages 1..={stages} ({name})"),
            s,
            format!("{verts} vertices out"),
        );
    }
    Ok(())
}

/// One training step of the shipped heart configuration (forward, backward and Adam) on
/// `device` with autodiff.
fn training_step(
    rows: &mut Vec<Row>,
    reps: u32,
    name: &str,
    device: Device,
    heart: &[u8],
) -> Result<(), String> {
    let device = device.autodiff();
    let model = Model::from_bytes(heart, &device).map_err(|e| e.to_string())?;
    let mut net = model.net.clone();
    let mut opt = AdamConfig::new().init();
    let x = Tensor::<5>::random([1, 1, 32, 32, 32], Distribution::Normal(0.0, 1.0), &device);
    let v0 = model.topology.initial_vertices(&device);
    let s = time(reps, || {
        let out = net.unet.forward(x.clone());
        let mesh = net
            .decoder
            .forward(&out.features, v0.clone(), &model.topology);
        let loss = out.logits.powi_scalar(2).mean()
            + mesh
                .vertices
                .last()
                .expect("a stage")
                .clone()
                .powi_scalar(2)
                .mean();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = opt.step(1e-4, net.clone(), grads);
    });
    add(
        rows,
        format!("training step 32³, 3 stages ({name} autodiff)"),
        s,
        "forward + backward + Adam".into(),
    );
    Ok(())
}

pub fn run(args: BenchArgs) -> Result<(), String> {
    let mut rows: Vec<Row> = Vec::new();
    let heart = default_weights(Organ::Heart).ok_or("no shipped heart model in this build")?;
    let cfg = UNet3dConfig::new(1, 5).with_levels(4).with_base_channels(8);
    let flops = cfg.flops_per_voxel();
    println!("U-Net (shipped heart config: 4 levels, 8 base channels): {flops:.0} FLOP per voxel");
    let sides: &[usize] = if args.quick {
        &[32, 64]
    } else {
        &[32, 64, 128]
    };
    network(
        &mut rows,
        args.reps,
        "flex",
        &Device::flex(),
        heart,
        sides,
        flops,
    )?;

    training_step(&mut rows, args.reps, "flex", Device::flex(), heart)?;

    // Chamfer 10k × 10k on the tensor backend, and the evaluation's exact CPU version.
    {
        let device = Device::flex();
        let a = Tensor::<2>::random([10_000, 3], Distribution::Uniform(-1.0, 1.0), &device);
        let b = Tensor::<2>::random([10_000, 3], Distribution::Uniform(-1.0, 1.0), &device);
        let s = time(args.reps, || {
            let _ = chamfer(a.clone(), b.clone()).into_data();
        });
        add(
            &mut rows,
            "Chamfer loss 10k × 10k (flex, brute force)".into(),
            s,
            format!("{:.0} Mpairs/s", 1e8 / s / 1e6),
        );
        let template = Template::preset(Organ::Heart, 4).map_err(|e| e.to_string())?;
        let p = OrientedPoints::of_class(&template.mesh, 0, 10_000, 1);
        let q = OrientedPoints::of_class(&template.mesh, 0, 10_000, 2);
        let s = time(args.reps, || {
            let _ = compare(&p, &q);
        });
        add(
            &mut rows,
            "Chamfer + NC metric 10k × 10k (grid NN)".into(),
            s,
            "exact nearest neighbours".into(),
        );
    }

    // Mesh and surface operations.
    let template = Template::preset(Organ::Heart, 3).map_err(|e| e.to_string())?;
    let s = time(args.reps, || {
        let _ = template.mesh.subdivide();
    });
    add(
        &mut rows,
        "subdivision heart L3 → L4".into(),
        s,
        format!("{} faces in", template.mesh.num_faces()),
    );
    let s = time(args.reps, || {
        let _ = self_intersections(&template.mesh.positions, &template.mesh.triangles);
    });
    add(
        &mut rows,
        "self-intersection check heart L3".into(),
        s,
        format!("{} faces", template.mesh.num_faces()),
    );
    let phantom =
        generate(Organ::Heart, 1000, &PhantomOptions::default()).map_err(|e| e.to_string())?;
    let spec = LabelSpec::from_named(Organ::Heart.parts());
    let s = time(args.reps, || {
        let _ = extract(&phantom.labels, &spec);
    });
    let voxels = phantom.labels.data.len() as f64;
    add(
        &mut rows,
        "surface extraction heart phantom 96³".into(),
        s,
        format!("{:.2} Mvox/s", voxels / s / 1e6),
    );

    // Last: the wgpu runtime keeps its memory pool resident, which would count in the peak of
    // every benchmark after it.
    if args.wgpu {
        let device = Device::wgpu(DeviceKind::DefaultDevice);
        network(&mut rows, args.reps, "wgpu", &device, heart, sides, flops)?;
        training_step(&mut rows, args.reps, "wgpu", device, heart)?;
    }

    let base = rows
        .iter()
        .find(|r| r.name.starts_with("U-Net forward 32³ (flex)"))
        .map_or(1.0, |r| r.median_s);
    let mut md = format!(
        "# printmesh bench\n\n`printmesh bench --reps {}{}{}`; median of {} runs after a warm-up. \
         U-Net: {flops:.0} FLOP per voxel (convolutions). Ratio: median / U-Net forward 32³ \
         (flex) of the same run. Peak RSS: the process's resident peak while that benchmark ran \
         (its inputs included).\n\n| benchmark | median s | ratio | throughput | peak RSS MiB |\n|---|---|---|---|---|\n",
        args.reps,
        if args.quick { " --quick" } else { "" },
        if args.wgpu { " --wgpu" } else { "" },
        args.reps
    );
    for r in &rows {
        md.push_str(&format!(
            "| {} | {:.4} | {:.2} | {} | {:.0} |\n",
            r.name,
            r.median_s,
            r.median_s / base,
            r.throughput,
            r.peak_mib
        ));
    }
    if let Some(path) = &args.output {
        crate::output::write_outputs(
            path,
            vec![printmesh::mesh::export::ExportFile::whole(md.into_bytes())],
            args.force,
        )?;
    }
    Ok(())
}
