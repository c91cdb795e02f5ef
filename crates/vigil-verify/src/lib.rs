//! # vigil-verify (under construction)
