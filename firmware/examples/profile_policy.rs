//! Where a policy's inference time goes: runs an `.onnx` policy with tract's optimised
//! plan on zero inputs and prints the slowest operators (mean per run, one core).
//!
//! `cargo run --release -p hestia-firmware --example profile_policy -- models/hestia-default.onnx`
//!
//! It found the exporter's attention layout that cost 5 of 8.7 ms per plan.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use tract_onnx::prelude::*;
use tract_onnx::tract_core::plan::{SimpleState, eval};

const WARMUP: usize = 10;
const RUNS: usize = 50;

fn main() -> Result<()> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "models/hestia-default.onnx".into());
    let model = tract_onnx::onnx()
        .model_for_path(&path)
        .with_context(|| format!("loading {path}"))?
        .into_optimized()?;
    let inputs: Vec<Tensor> = (0..model.inputs.len())
        .map(|i| -> Result<Tensor> {
            let fact = model.input_fact(i)?;
            let shape = fact
                .shape
                .as_concrete()
                .context("the policy's inputs have fixed shapes")?;
            Tensor::zero::<f32>(shape)
        })
        .collect::<Result<_>>()?;
    let names: Vec<String> = model
        .nodes()
        .iter()
        .map(|n| format!("{} ({})", n.name, n.op().name()))
        .collect();
    let plan = model.into_runnable()?;
    let mut per_node = vec![Duration::ZERO; names.len()];
    let mut total = Duration::ZERO;
    for run in 0..WARMUP + RUNS {
        let mut state = SimpleState::new(&plan)?;
        let timed = run >= WARMUP;
        let t0 = Instant::now();
        state.run_plan_with_eval(
            inputs.iter().cloned().map(TValue::from).collect(),
            |session, op_state, node, input| {
                let t = Instant::now();
                let out = eval(session, op_state, node, input);
                if timed {
                    per_node[node.id] += t.elapsed();
                }
                out
            },
        )?;
        if timed {
            total += t0.elapsed();
        }
    }
    let ms = |d: Duration| d.as_secs_f64() * 1e3 / RUNS as f64;
    println!("{path}: {:.3} ms per inference (mean of {RUNS})", ms(total));
    let mut order: Vec<usize> = (0..names.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(per_node[i]));
    for &i in order.iter().take(15) {
        println!("{:8.3} ms  {}", ms(per_node[i]), names[i]);
    }
    Ok(())
}
