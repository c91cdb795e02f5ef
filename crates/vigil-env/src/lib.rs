//! # vigil-env (under construction)
