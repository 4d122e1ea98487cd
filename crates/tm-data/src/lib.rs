//! Synthetic bodies from the MakeHuman assets and pair sets in the authors' layout.
//!
//! Not built yet: issue #4 (body model, posing, `data generate`). The crate exists so the
//! workspace shows where that code goes: it depends on `tm-geom` only, never on Burn.
#![warn(missing_docs)]
