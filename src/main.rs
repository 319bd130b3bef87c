//! Thin entry point: parse, dispatch, map errors to exit codes (0 ok, 2 error).
use clap::Parser;

fn main() {
    let cli = crossnorm::cli::Cli::parse();
    match crossnorm::cli::run(cli) {
        Ok(()) => {}
        Err(err) => {
            // A closed stdout (e.g. `| head`) is not an error worth reporting.
            if err.chain().any(|c| {
                c.downcast_ref::<std::io::Error>().map(|e| e.kind())
                    == Some(std::io::ErrorKind::BrokenPipe)
            }) {
                std::process::exit(0);
            }
            // One line: the whole cause chain.
            let msg: Vec<String> = err.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", msg.join(": "));
            // A sweep that ended unfinished, or a task stopped by SIGTERM after saving
            // its state, has its own code; every other error is bad input (2).
            std::process::exit(crossnorm::cli::sweep::exit_code(&err).unwrap_or(2));
        }
    }
}
