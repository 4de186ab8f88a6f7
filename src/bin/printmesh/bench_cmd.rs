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
use printmesh::model::conv3::set_kernels;
use printmesh::model::{DecoderTopology, UNet3dConfig};
use printmesh::phantom::OrganPhantom;
use printmesh::phantom::{PhantomOptions, generate};
use printmesh::reconstruct::fit::{FIT_PASSES, fit_to_probabilities};
use printmesh::reconstruct::{Model, defaults::default_weights, reconstruct};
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
    /// Also time the same U-Net in PyTorch on the CPU with this Python (which must have
    /// torch), from tests/reference/unet_torch.py built into this binary, and give the ratios.
    #[arg(long, value_name = "PYTHON")]
    torch: Option<PathBuf>,
}

/// The machine a run measured: the CPU's model name (Linux), the threads, and which of the
/// 3×3×3 convolution kernels runs (their speed differs by ISA, so figures only compare within
/// one machine).
fn machine() -> String {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map_or("unknown CPU", str::trim);
    format!(
        "{model}, {} threads; 3×3×3 convolution kernels: {:?}",
        rayon::current_num_threads(),
        printmesh::model::conv3::kernel::Isa::detect()
    )
}

/// tests/reference/unet_torch.py, run by `--torch` (fed to Python on its standard input).
const TORCH_REFERENCE: &str = include_str!("../../../tests/reference/unet_torch.py");

/// What the PyTorch reference measured: its version and threads, and seconds per benchmark
/// (`forward_<side>`, `train_step_<side>`).
struct TorchTimes {
    version: String,
    threads: u64,
    seconds: std::collections::BTreeMap<String, f64>,
}

/// Runs the PyTorch reference with as many threads as flex uses here.
fn torch_reference(
    python: &std::path::Path,
    sides: &[usize],
    reps: u32,
) -> Result<TorchTimes, String> {
    use std::io::Write;
    let threads = rayon::current_num_threads();
    let sides: Vec<String> = sides.iter().map(|s| s.to_string()).collect();
    println!(
        "PyTorch reference ({}, {threads} threads) ...",
        python.display()
    );
    let mut child = std::process::Command::new(python)
        .args([
            "-",
            "--threads",
            &threads.to_string(),
            "--sides",
            &sides.join(","),
            "--reps",
            &reps.to_string(),
        ])
        .env("GLIBC_TUNABLES", crate::heap::GLIBC_TUNABLES)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("could not run {}: {e}", python.display()))?;
    child
        .stdin
        .take()
        .expect("piped stdin")
        .write_all(TORCH_REFERENCE.as_bytes())
        .map_err(|e| {
            format!(
                "could not feed the PyTorch reference to {}: {e}",
                python.display()
            )
        })?;
    let out = child
        .wait_with_output()
        .map_err(|e| format!("the PyTorch reference failed: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "the PyTorch reference failed ({}); is torch installed for {}?",
            out.status,
            python.display()
        ));
    }
    let json: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("the PyTorch reference printed no JSON: {e}"))?;
    let mut times = TorchTimes {
        version: json["torch"].as_str().unwrap_or("?").to_string(),
        threads: json["threads"].as_u64().unwrap_or(0),
        seconds: Default::default(),
    };
    for (key, value) in json.as_object().into_iter().flatten() {
        if let Some(s) = value
            .as_f64()
            .filter(|_| key.starts_with("forward_") || key.starts_with("train_step_"))
        {
            println!("{:<44} {:>10.4} s", format!("PyTorch {key}"), s);
            times.seconds.insert(key.clone(), s);
        }
    }
    Ok(times)
}

/// The flex rows as ratios to PyTorch's time for the same work (below 1: faster than PyTorch).
fn torch_table(torch: &TorchTimes, rows: &[Row], sides: &[usize]) -> String {
    let median = |name: &str| rows.iter().find(|r| r.name == name).map(|r| r.median_s);
    let mut md = format!(
        "\n## Against PyTorch\n\nThe same U-Net in PyTorch {} on the CPU ({} threads), \
         tests/reference/unet_torch.py, run by this command (`--torch`) right after the rows \
         above, with printmesh's allocator policy (`GLIBC_TUNABLES={}`: large blocks from the \
         heap, never trimmed; PyTorch is faster with it). Ratio: printmesh's median / PyTorch's (below 1: printmesh is faster).\n\n\
         | benchmark | PyTorch s | flex s | flex / PyTorch | flex with burn's own ops / PyTorch |\n|---|---|---|---|---|\n",
        torch.version,
        torch.threads,
        crate::heap::GLIBC_TUNABLES
    );
    for &n in sides {
        for (what, key, ours) in [
            (
                "U-Net forward",
                format!("forward_{n}"),
                format!("U-Net forward {n}³"),
            ),
            (
                "U-Net training step",
                format!("train_step_{n}"),
                format!("U-Net training step {n}³"),
            ),
        ] {
            let Some(&t) = torch.seconds.get(&key) else {
                continue;
            };
            let suffix = if what == "U-Net forward" {
                ""
            } else {
                " autodiff"
            };
            let ratio =
                |name: String| median(&name).map_or("–".to_string(), |s| format!("{:.2}", s / t));
            let flex = median(&format!("{ours} (flex{suffix})"));
            md.push_str(&format!(
                "| {what} {n}³ | {t:.4} | {} | {} | {} |\n",
                flex.map_or("–".to_string(), |s| format!("{s:.4}")),
                ratio(format!("{ours} (flex{suffix})")),
                ratio(format!("{ours} (flex, burn's ops{suffix})")),
            ));
        }
    }
    md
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

/// Starts a new peak-RSS measurement: the memory the last benchmarks freed goes back to the
/// kernel (the CLI otherwise keeps it, `heap.rs`), then writing 5 to clear_refs resets VmHWM
/// to the current resident size (Linux ≥ 4.0; elsewhere the peak stays the process's so far).
fn reset_peak_rss() {
    crate::heap::release_freed_memory();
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

/// U-Net forward passes of the shipped heart model on one device, per grid side.
fn unet_forward(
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
    Ok(())
}

/// U-Net training steps of the shipped heart configuration on one device, per grid side:
/// forward, the mean square of the logits, backward and Adam, as
/// tests/reference/unet_torch.py times them in PyTorch.
fn unet_training_steps(
    rows: &mut Vec<Row>,
    reps: u32,
    name: &str,
    device: Device,
    heart: &[u8],
    sides: &[usize],
) -> Result<(), String> {
    let device = device.autodiff();
    let model = Model::from_bytes(heart, &device).map_err(|e| e.to_string())?;
    for &n in sides {
        let mut unet = model.net.unet.clone();
        let mut opt = AdamConfig::new().init();
        let x = Tensor::<5>::random([1, 1, n, n, n], Distribution::Normal(0.0, 1.0), &device);
        let s = time(reps, || {
            let loss = unet.forward(x.clone()).logits.powi_scalar(2).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &unet);
            unet = opt.step(1e-4, unet.clone(), grads);
        });
        add(
            rows,
            format!("U-Net training step {n}³ ({name} autodiff)"),
            s,
            "forward + backward + Adam".into(),
        );
    }
    Ok(())
}

/// The decoder's stages on the 32³ features of the shipped heart model, on one device.
fn decoder_stages(
    rows: &mut Vec<Row>,
    reps: u32,
    name: &str,
    device: &Device,
    heart: &[u8],
) -> Result<(), String> {
    let model = Model::from_bytes(heart, device).map_err(|e| e.to_string())?;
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

/// The anti-aliased resampling of a scan the size of the real cardiac MR (510 × 640 × 83 at
/// 0.7 × 0.7 × 1.1 mm) onto 32³ grids: over its whole field (the localiser's pass) and over a
/// 130 mm box (a fine pass), computed axis by axis, and with the grid turned by 0.01° so that
/// every sub-sample is interpolated on its own (the oblique path: the same run's baseline).
fn resampling(rows: &mut Vec<Row>, reps: u32) -> Result<(), String> {
    use glam::{DMat3, DMat4, DVec3};
    use printmesh::volume::orientation::WorldBox;
    use printmesh::volume::physical::{Resampling, resample_image_filtered};
    use printmesh::volume::preprocess::VoxelBox;
    let dims = [510, 640, 83];
    let data = (0..dims.iter().product::<usize>())
        .map(|i| (i % 251) as f32)
        .collect();
    let affine = DMat4::from_scale(DVec3::new(0.7, 0.7, 1.1));
    let scan = printmesh::volume::Volume::new(dims, data, affine).map_err(|e| e.to_string())?;
    let whole = WorldBox::of_voxels(&scan, VoxelBox::all(dims));
    let centre = (whole.lo + whole.hi) * 0.5;
    let organ = WorldBox {
        lo: centre - DVec3::splat(65.0),
        hi: centre + DVec3::splat(65.0),
    };
    for (what, world) in [("whole field", whole), ("130 mm box", organ)] {
        let map = Resampling::Isotropic
            .mapping(&scan, world, [32; 3])
            .map_err(|e| e.to_string())?;
        let turned = map.transformed(
            &scan,
            DMat3::from_rotation_z(1e-2f64.to_radians()),
            DVec3::ZERO,
        );
        let fast = time(reps, || {
            let _ = resample_image_filtered(&scan, &map);
        });
        let slow = time(reps, || {
            let _ = resample_image_filtered(&scan, &turned);
        });
        let name = |how: &str| format!("resampling 510×640×83 → 32³, {what} ({how})");
        add(rows, name("axis by axis"), fast, "anti-aliased".into());
        add(
            rows,
            name("every sub-sample, grid turned 0.01°"),
            slow,
            format!("{:.1}× the axis-by-axis time", slow / fast),
        );
    }
    Ok(())
}

pub fn run(args: BenchArgs) -> Result<(), String> {
    let mut rows: Vec<Row> = Vec::new();
    let heart = default_weights(Organ::Heart).ok_or("no shipped heart model in this build")?;
    let cfg = UNet3dConfig::new(1, 5).with_levels(4).with_base_channels(8);
    let flops = cfg.flops_per_voxel();
    println!("Machine: {}", machine());
    println!("U-Net (shipped heart config: 4 levels, 8 base channels): {flops:.0} FLOP per voxel");
    let sides: &[usize] = if args.quick {
        &[32, 64]
    } else {
        &[32, 64, 128]
    };
    let cpu = Device::flex();
    unet_forward(&mut rows, args.reps, "flex", &cpu, heart, sides, flops)?;
    unet_training_steps(&mut rows, args.reps, "flex", cpu.clone(), heart, sides)?;
    // The baseline of the same run: flex with burn's own operations for all of the U-Net.
    set_kernels(false);
    let burn_conv = "flex, burn's ops";
    let result =
        unet_forward(&mut rows, args.reps, burn_conv, &cpu, heart, sides, flops).and_then(|()| {
            unet_training_steps(&mut rows, args.reps, burn_conv, cpu.clone(), heart, sides)
        });
    set_kernels(true);
    result?;
    decoder_stages(&mut rows, args.reps, "flex", &cpu, heart)?;
    training_step(&mut rows, args.reps, "flex", cpu.clone(), heart)?;
    let torch = match &args.torch {
        Some(python) => Some(torch_reference(python, sides, args.reps)?),
        None => None,
    };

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

    resampling(&mut rows, args.reps)?;

    // The fit `reconstruct` runs by default, on the shipped heart model's mesh and probabilities of
    // a phantom (the reconstruction itself is timed by the rows above, not here).
    {
        let model = Model::from_bytes(heart, &cpu).map_err(|e| e.to_string())?;
        let rec = reconstruct(&model, &phantom.image, &cpu).map_err(|e| e.to_string())?;
        let s = time(args.reps, || {
            let mut mesh = rec.mesh.clone();
            let _ = fit_to_probabilities(&mut mesh, &rec.probabilities, FIT_PASSES);
        });
        add(
            &mut rows,
            format!("fit to probabilities heart ({FIT_PASSES} passes)"),
            s,
            format!("{} vertices", rec.mesh.num_vertices()),
        );
    }

    // Last: the wgpu runtime keeps its memory pool resident, which would count in the peak of
    // every benchmark after it.
    if args.wgpu {
        let device = Device::wgpu(DeviceKind::DefaultDevice);
        unet_forward(&mut rows, args.reps, "wgpu", &device, heart, sides, flops)?;
        decoder_stages(&mut rows, args.reps, "wgpu", &device, heart)?;
        training_step(&mut rows, args.reps, "wgpu", device, heart)?;
    }

    let base = rows
        .iter()
        .find(|r| r.name.starts_with("U-Net forward 32³ (flex)"))
        .map_or(1.0, |r| r.median_s);
    let mut md = format!(
        "# printmesh bench\n\n`printmesh bench --reps {}{}{}{}` on {}; median of {} runs after a warm-up. \
         U-Net: {flops:.0} FLOP per voxel (convolutions). Ratio: median / U-Net forward 32³ \
         (flex) of the same run. Peak RSS: the process's resident peak while that benchmark ran \
         (its inputs included).\n\n| benchmark | median s | ratio | throughput | peak RSS MiB |\n|---|---|---|---|---|\n",
        args.reps,
        if args.quick { " --quick" } else { "" },
        if args.wgpu { " --wgpu" } else { "" },
        if args.torch.is_some() {
            " --torch PYTHON"
        } else {
            ""
        },
        machine(),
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
    if let Some(torch) = &torch {
        md.push_str(&torch_table(torch, &rows, sides));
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
