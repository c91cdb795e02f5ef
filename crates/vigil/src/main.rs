//! `vigil`: the command line of vigil — safe deep reinforcement learning by verifying
//! task-level properties (the commands are in the library, [`vigil::run`]).

fn main() -> std::process::ExitCode {
    std::process::ExitCode::from(vigil::run(std::env::args_os()))
}
