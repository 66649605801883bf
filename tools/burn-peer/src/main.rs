//! Times burn's wgpu backend on the GEMM, 3x3 conv and attention rows that `vidm bench` measures,
//! so both engines can be compared on one adapter. See README.md.

use std::panic::{self, AssertUnwindSafe};
use std::time::Instant;

use burn::tensor::module::{attention, conv2d};
use burn::tensor::ops::{AttentionModuleOptions, ConvOptions};
use burn::tensor::{Device, Distribution, Tensor};

#[derive(Clone, Copy)]
enum Op {
    /// [m, k] x [k, n].
    Gemm { m: usize, k: usize, n: usize },
    /// 3x3, padding 1, stride 1, with bias, c -> c channels; input [batch, c, side, side].
    Conv3x3 { batch: usize, c: usize, side: usize },
    /// Scaled dot-product attention; q, k, v [1, heads, len, dim].
    Attention { heads: usize, len: usize, dim: usize },
}

impl Op {
    /// A multiply-add counts as 2.
    fn flops(self) -> f64 {
        let n = match self {
            Op::Gemm { m, k, n } => 2 * m * n * k,
            Op::Conv3x3 { batch, c, side } => 2 * batch * side * side * c * c * 9,
            Op::Attention { heads, len, dim } => 4 * heads * len * len * dim,
        };
        n as f64
    }
}

/// Named as `vidm bench` names them.
const ROWS: [(&str, Op); 9] = [
    ("gemm 16384x512x512", Op::Gemm { m: 16384, k: 512, n: 512 }),
    ("gemm 4096x1024x1024", Op::Gemm { m: 4096, k: 1024, n: 1024 }),
    ("gemm 4096x4608x512", Op::Gemm { m: 4096, k: 4608, n: 512 }),
    ("conv3x3 unet@32 512->512", Op::Conv3x3 { batch: 4, c: 512, side: 32 }),
    ("conv3x3 unet@64 256->256", Op::Conv3x3 { batch: 4, c: 256, side: 64 }),
    ("attention L4096 d64 h8", Op::Attention { heads: 8, len: 4096, dim: 64 }),
    ("attention L1024 d64 h8", Op::Attention { heads: 8, len: 1024, dim: 64 }),
    ("attention L256 d64 h8", Op::Attention { heads: 8, len: 256, dim: 64 }),
    ("attention L64 d64 h8", Op::Attention { heads: 8, len: 64, dim: 64 }),
];

struct Args {
    only: Vec<String>,
    runs: usize,
    warmup: usize,
    json: Option<String>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args { only: Vec::new(), runs: 5, warmup: 2, json: None };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--only" => args.only.extend(value()?.split(',').map(str::to_owned)),
            "--runs" => args.runs = value()?.parse().map_err(|e| format!("--runs: {e}"))?,
            "--warmup" => args.warmup = value()?.parse().map_err(|e| format!("--warmup: {e}"))?,
            "--json" => args.json = Some(value()?),
            "-h" | "--help" => {
                println!("usage: burn-peer [--only SUBSTR[,SUBSTR]] [--runs N] [--warmup N] [--json FILE]");
                std::process::exit(0);
            }
            _ => return Err(format!("unknown argument {flag:?} (try --help)")),
        }
    }
    if args.runs == 0 {
        return Err("--runs must be at least 1".into());
    }
    Ok(args)
}

/// Waits for the queued work, `out` included: fusion defers execution, and holding `out` until
/// the device is idle keeps its producing kernel from being dropped unexecuted.
fn finish<const D: usize>(out: Tensor<D>, device: &Device) -> Result<(), String> {
    let synced = device.sync().map_err(|e| e.to_string());
    drop(out);
    synced
}

/// Median wall time in ms of `runs` timed calls, after `warmup` untimed ones (where burn autotunes).
fn measure(op: Op, device: &Device, warmup: usize, runs: usize) -> Result<f64, String> {
    let dist = Distribution::Normal(0.0, 1.0);
    let step: Box<dyn Fn() -> Result<(), String>> = match op {
        Op::Gemm { m, k, n } => {
            let a = Tensor::<2>::random([m, k], dist, device);
            let b = Tensor::<2>::random([k, n], dist, device);
            Box::new(move || finish(a.clone().matmul(b.clone()), device))
        }
        Op::Conv3x3 { batch, c, side } => {
            let x = Tensor::<4>::random([batch, c, side, side], dist, device);
            let w = Tensor::<4>::random([c, c, 3, 3], dist, device);
            let bias = Tensor::<1>::random([c], dist, device);
            let options = ConvOptions::new([1, 1], [1, 1], [1, 1], 1);
            Box::new(move || {
                let out = conv2d(x.clone(), w.clone(), Some(bias.clone()), options.clone());
                finish(out, device)
            })
        }
        Op::Attention { heads, len, dim } => {
            let [q, k, v] = [0; 3].map(|_| Tensor::<4>::random([1, heads, len, dim], dist, device));
            Box::new(move || {
                let options = AttentionModuleOptions::default(); // scale 1/sqrt(dim), no mask
                finish(attention(q.clone(), k.clone(), v.clone(), None, None, options), device)
            })
        }
    };
    device.sync().map_err(|e| e.to_string())?; // inputs exist before the first call
    for _ in 0..warmup {
        step()?;
    }
    let mut ms = (0..runs)
        .map(|_| {
            let start = Instant::now();
            step().map(|()| start.elapsed().as_secs_f64() * 1e3)
        })
        .collect::<Result<Vec<_>, _>>()?;
    ms.sort_by(f64::total_cmp);
    let mid = ms.len() / 2;
    Ok(if ms.len() % 2 == 1 { ms[mid] } else { (ms[mid - 1] + ms[mid]) / 2.0 })
}

fn panic_text(payload: Box<dyn std::any::Any + Send>) -> String {
    match payload.downcast::<String>() {
        Ok(s) => *s,
        Err(payload) => payload.downcast_ref::<&str>().map_or("panic".into(), |s| s.to_string()),
    }
}

fn main() {
    let args = parse_args().unwrap_or_else(|e| {
        eprintln!("burn-peer: {e}");
        std::process::exit(2);
    });

    // Initialized explicitly rather than lazily so the adapter it picked can be named.
    let device = match Device::wgpu_options().init_with_setup() {
        Ok((device, setup)) => {
            let info = setup.adapter.get_info();
            println!("adapter: {} ({:?}, {} {})", info.name, info.backend, info.driver, info.driver_info);
            device
        }
        Err(e) => {
            eprintln!("burn-peer: no wgpu device: {e}");
            std::process::exit(1);
        }
    };

    let mut report = Vec::new();
    for (name, op) in ROWS {
        if !args.only.is_empty() && !args.only.iter().any(|s| name.contains(s.as_str())) {
            continue;
        }
        // A kernel the adapter cannot run may panic inside burn: report the row, go on to the next.
        let result = panic::catch_unwind(AssertUnwindSafe(|| measure(op, &device, args.warmup, args.runs)))
            .unwrap_or_else(|payload| Err(panic_text(payload)));
        let row = match result {
            Ok(ms) => {
                let gflops = op.flops() / (ms * 1e6);
                println!("{name}\t{ms:.3}\t{gflops:.1}");
                serde_json::json!({ "name": name, "ms": ms, "gflops": gflops, "error": null })
            }
            Err(e) => {
                println!("{name}\tfailed\t{}", e.replace(['\n', '\t'], " "));
                serde_json::json!({ "name": name, "ms": null, "gflops": null, "error": e })
            }
        };
        report.push(row);
    }

    if let Some(path) = args.json {
        let text = serde_json::to_string_pretty(&report).expect("JSON of plain values");
        if let Err(e) = std::fs::write(&path, text + "\n") {
            eprintln!("burn-peer: writing {path}: {e}");
            std::process::exit(1);
        }
    }
}
