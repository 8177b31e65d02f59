//! The on-disk index: format, writer, reader, verify (see `index-format.md`).
