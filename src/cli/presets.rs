//! `crossnorm presets`: the named presets with every value.
use anyhow::Result;
use clap::Args as ClapArgs;

use crate::rl::presets::{self, PRESETS};

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// Only this preset.
    pub name: Option<String>,
    /// Print JSON (one object per preset) instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    if let Some(name) = &args.name {
        presets::preset(name)?;
    }
    let chosen = PRESETS
        .iter()
        .filter(|p| args.name.as_deref().is_none_or(|n| n == p.name));
    let mut json = serde_json::Map::new();
    for p in chosen {
        let c = (p.build)();
        if args.json {
            json.insert(p.name.into(), serde_json::to_value(&c)?);
            continue;
        }
        println!("{}  — {}", p.name, p.source);
        let value = serde_json::to_value(&c)?;
        for (k, v) in value.as_object().expect("struct") {
            if k != "preset" {
                println!("    {k:<18} {v}");
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&json)?);
    }
    Ok(())
}
