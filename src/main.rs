//! `sensorless`: the command-line tool. All the work is in the library (`sensorless::cli`).

fn main() -> std::process::ExitCode {
    sensorless::cli::main()
}
