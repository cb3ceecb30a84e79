//! `funnel`: see the library ([`funnel::main`]).

fn main() -> std::process::ExitCode {
    funnel::main()
}
