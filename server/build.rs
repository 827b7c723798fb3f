//! Builds the server again when a file is added to `assets/` or removed from it:
//! rust-embed embeds each file it found with `include_bytes!`, so cargo sees an edit to
//! one of them, but not a new file beside them.

fn main() {
    println!("cargo:rerun-if-changed=assets");
}
