//! The runtime's one error type.

use itd3_core::WeightError;

/// Why a weight file could not become a [`crate::Policy`].
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// The file itself is invalid, or holds other specs than the firmware expects.
    Weights(WeightError),
    /// The model needs more scratch than this `Policy` type was built with.
    ScratchTooSmall {
        /// Floats the model needs.
        needed: usize,
        /// Floats available.
        available: usize,
    },
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Error::Weights(e) => write!(f, "{e}"),
            Error::ScratchTooSmall { needed, available } => write!(
                f,
                "model needs {needed} floats of scratch but the policy was built with {available}"
            ),
        }
    }
}

impl core::error::Error for Error {}

impl From<WeightError> for Error {
    fn from(e: WeightError) -> Self {
        Error::Weights(e)
    }
}
