//! Empty: this crate exists for its build script, which emits link lines.
