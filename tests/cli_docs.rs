//! docs/cli.md against the binary's own `--help`: every subcommand has a section
//! headed `` ## `crossnorm PATH` ``, every flag of that subcommand appears in the
//! section's flag table, the table lists no flag the subcommand lacks, and no section
//! names a subcommand that does not exist. A flag added, renamed or removed without the
//! reference following fails here.
use std::collections::{BTreeMap, BTreeSet};

mod common;
use common::crossnorm;

/// What `crossnorm PATH --help` says: the flags (without `--help`, `--version`) and the
/// subcommands (without `help`).
struct Help {
    flags: BTreeSet<String>,
    subcommands: Vec<String>,
}

fn help(path: &[String]) -> Help {
    let out = crossnorm().args(path).arg("--help").output().unwrap();
    assert!(
        out.status.success(),
        "crossnorm {} --help failed: {}",
        path.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut flags = BTreeSet::new();
    let mut subcommands = Vec::new();
    let mut section = "";
    for line in text.lines() {
        if line.trim().is_empty() {
            continue;
        }
        if !line.starts_with(' ') {
            section = line.trim_end_matches(':');
            continue;
        }
        // Entries sit at an indent of 2 to 6; their wrapped descriptions deeper.
        let indent = line.len() - line.trim_start().len();
        if !(2..=6).contains(&indent) {
            continue;
        }
        let entry = line.trim_start();
        match section {
            "Options" => {
                let long = entry
                    .split_whitespace()
                    .find_map(|w| w.strip_prefix("--"))
                    .map(|w| w.trim_end_matches(','));
                if let Some(flag) = long {
                    if flag != "help" && flag != "version" {
                        flags.insert(format!("--{flag}"));
                    }
                }
            }
            "Commands" => {
                let name = entry.split_whitespace().next().unwrap();
                if name != "help" {
                    subcommands.push(name.to_string());
                }
            }
            _ => {}
        }
    }
    Help { flags, subcommands }
}

/// Every command path below the root, with its help, depth first.
fn walk(path: Vec<String>, into: &mut Vec<(Vec<String>, Help)>) {
    let h = help(&path);
    let children: Vec<Vec<String>> = h
        .subcommands
        .iter()
        .map(|c| {
            let mut p = path.clone();
            p.push(c.clone());
            p
        })
        .collect();
    into.push((path, h));
    for child in children {
        walk(child, into);
    }
}

/// The sections of docs/cli.md headed `` ## `crossnorm …` ``: command path → section text.
fn sections(doc: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut current: Option<(String, String)> = None;
    for line in doc.lines() {
        if let Some(rest) = line.strip_prefix("## ") {
            if let Some((name, text)) = current.take() {
                out.insert(name, text);
            }
            if let Some(cmd) = rest
                .strip_prefix("`crossnorm")
                .and_then(|r| r.strip_suffix('`'))
            {
                current = Some((cmd.trim().to_string(), String::new()));
            }
            continue;
        }
        if let Some((_, text)) = current.as_mut() {
            text.push_str(line);
            text.push('\n');
        }
    }
    if let Some((name, text)) = current {
        out.insert(name, text);
    }
    out
}

/// Flags in the first cell of a table row: `` | `--flag VALUE` | … ``.
fn table_flags(section: &str) -> BTreeSet<String> {
    section
        .lines()
        .filter_map(|l| l.trim_start().strip_prefix('|'))
        .filter_map(|row| row.split('|').next())
        .flat_map(|cell| {
            cell.split('`')
                .filter_map(|code| code.split_whitespace().next())
                .filter(|w| {
                    w.strip_prefix("--")
                        .is_some_and(|f| f.starts_with(|c: char| c.is_ascii_alphanumeric()))
                })
                .map(|w| w.split('=').next().unwrap().to_string())
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn cli_reference_lists_every_subcommand_and_flag() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/cli.md");
    let doc = common::read(&path);
    let sections = sections(&doc);
    let mut commands = Vec::new();
    walk(Vec::new(), &mut commands);
    assert!(
        commands.len() > 10,
        "the help walk found only {} commands",
        commands.len()
    );

    let mut problems = Vec::new();
    for (path, h) in &commands {
        let name = path.join(" ");
        // A group with no flags of its own (`bench`, `plot`) is documented by its members.
        let own: BTreeSet<String> = if path.is_empty() {
            h.flags.clone()
        } else {
            h.flags
                .iter()
                .filter(|f| *f != "--threads")
                .cloned()
                .collect()
        };
        if !path.is_empty() && own.is_empty() && !h.subcommands.is_empty() {
            continue;
        }
        let Some(text) = sections.get(&name) else {
            problems.push(format!("no section ## `crossnorm {name}`"));
            continue;
        };
        let listed = table_flags(text);
        for f in own.difference(&listed) {
            problems.push(format!(
                "`crossnorm {name}`: flag {f} missing from its table"
            ));
        }
        for f in listed.difference(&own) {
            problems.push(format!(
                "`crossnorm {name}`: the table lists {f}, which the command lacks"
            ));
        }
    }
    let known: BTreeSet<String> = commands.iter().map(|(p, _)| p.join(" ")).collect();
    for name in sections.keys() {
        if !known.contains(name) {
            problems.push(format!("section ## `crossnorm {name}`: no such command"));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/cli.md is out of step with --help:\n{}",
        problems.join("\n")
    );
}
