//! `crossnorm presets`: a compact table of the presets (the columns of the paper's
//! Table 1 plus network widths), or every resolved field of one preset.
use anyhow::Result;
use clap::Args as ClapArgs;

use crate::rl::presets::{self, Config, CriticNorm, PRESETS};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// Only this preset, with every field.
    pub name: Option<String>,
    /// Resolve the values for this env (Humanoid's learning rate, the start steps).
    #[arg(long)]
    pub env: Option<String>,
    /// Print JSON, an object of preset name → every field, instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let chosen: Vec<&presets::Preset> = match &args.name {
        Some(name) => vec![presets::find(name)?],
        None => PRESETS.iter().collect(),
    };
    let resolved = |p: &presets::Preset| -> Config {
        match &args.env {
            Some(env) => {
                let mut c = p.for_env(env);
                c.start_steps = Some(c.start_steps_for(env));
                c
            }
            None => (p.build)(),
        }
    };
    if args.json {
        let mut json = serde_json::Map::new();
        for p in &chosen {
            json.insert(p.name.into(), serde_json::to_value(resolved(p))?);
        }
        println!("{}", serde_json::to_string_pretty(&json)?);
        return Ok(());
    }
    if args.name.is_some() {
        let p = chosen[0];
        match p.paper {
            presets::Paper::CrossNorm => {
                println!("{} (Fig. {}) — {}", p.name, figures(p.figures), p.source)
            }
            presets::Paper::CrossQ => println!("{} (CrossQ) — {}", p.name, p.source),
        }
        if let Some(env) = &args.env {
            println!("    resolved for {env}");
        }
        let value = serde_json::to_value(resolved(p))?;
        for (k, v) in value.as_object().expect("a struct serializes to an object") {
            if k != "preset" {
                println!("    {k:<18} {v}");
            }
        }
        return Ok(());
    }
    println!(
        "{:<24} {:<7} {:<5} {:<20} {:<5} {:<11} {:<6} {:<11} {:<8} {:<8} {:<8}",
        "preset",
        "fig",
        "algo",
        "critic norm",
        "α",
        "lr a/c",
        "τ",
        "batch",
        "optim",
        "actor",
        "critic"
    );
    for p in chosen {
        let c = resolved(p);
        println!(
            "{:<24} {:<7} {:<5} {:<20} {:<5} {:<11} {:<6} {:<11} {:<8} {:<8} {:<8}",
            p.name,
            figures(p.figures),
            json_name(&c.algo),
            json_name(&c.critic_norm),
            alpha(&c),
            format!("{:e}/{:e}", c.actor_lr, c.critic_lr),
            if c.target_networks {
                format!("{:e}", c.tau)
            } else {
                "no TN".into()
            },
            match c.stats_batch {
                Some(m) => format!("{} ({m})", c.batch_size),
                None => c.batch_size.to_string(),
            },
            json_name(&c.optimizer),
            widths(&c.actor_hidden),
            widths(&c.critic_hidden),
        );
    }
    Ok(())
}

/// The value's name as config.json writes it.
fn json_name<T: serde::Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        other => format!("{other:?}"),
    }
}

/// α where it means something (the concatenated-pass norms), else "–" as in Table 1.
fn alpha(c: &Config) -> String {
    match c.critic_norm {
        CriticNorm::CrossNorm | CriticNorm::CrossRenorm | CriticNorm::CrossNormMeanOnly => {
            c.cross_alpha.to_string()
        }
        _ => "–".into(),
    }
}

/// The figures of the CrossNorm paper, comma-separated; "–" for none (CrossQ).
fn figures(f: &[u32]) -> String {
    if f.is_empty() {
        return "–".into();
    }
    f.iter().map(u32::to_string).collect::<Vec<_>>().join(",")
}

fn widths(w: &[usize]) -> String {
    w.iter().map(usize::to_string).collect::<Vec<_>>().join("-")
}
