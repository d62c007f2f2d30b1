//! End-to-end tests of the `quadtune` binary: each module runs the built
//! executable through `util::TestCommand` and checks what one command prints,
//! writes and exits with. One module per command; `bad_input` holds the
//! checks that cut across commands, `common` the fixtures several share.

mod common;
mod util;

mod assess;
mod bad_input;
mod bench;
mod compare;
mod deploy;
mod front;
mod identify;
mod optimize;
mod report;
mod serve;
mod simulate;
mod stacks;
mod sweep;
