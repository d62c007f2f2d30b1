//! The one error type of quadtune-tune. An input that is malformed or
//! physically impossible is [`Error::Input`] (sim's error, naming the file,
//! field and reason); a request with bad fields is [`Error::Invalid`], every
//! field at once; context variants say which axis or file a failure belongs
//! to. Gains that make the vehicle diverge are a result, never an error, and
//! so is a convex design with no feasible start (an axis status).

use std::path::PathBuf;

use quadtune_sim::{Axis, Problems};

/// What can go wrong in quadtune-tune.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file that cannot be read, parsed or accepted.
    #[error(transparent)]
    Input(#[from] quadtune_sim::Error),
    /// A request with bad fields, every one of them.
    #[error("{0}")]
    Invalid(Problems),
    /// The search machinery failed (argmin or the conic solver).
    #[error("search failed: {0}")]
    Search(String),
    /// A picture could not be drawn.
    #[error("plotting failed: {0}")]
    Plot(String),
    /// A file's contents do not say what this reads from it.
    #[error("{0}")]
    Content(String),
    /// `source`, while working on `axis`.
    #[error("{axis}: {source}")]
    WithAxis {
        /// The axis.
        axis: Axis,
        /// What went wrong.
        source: Box<Error>,
    },
    /// `source`, while working on `path`.
    #[error("{}: {source}", path.display())]
    WithFile {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: Box<Error>,
    },
}

impl Error {
    /// This error, said of `axis`.
    pub fn on_axis(self, axis: Axis) -> Self {
        Error::WithAxis {
            axis,
            source: Box::new(self),
        }
    }

    /// This error, said of the file `path`.
    pub fn in_file(self, path: impl Into<PathBuf>) -> Self {
        Error::WithFile {
            path: path.into(),
            source: Box::new(self),
        }
    }
}

impl From<argmin::core::Error> for Error {
    fn from(e: argmin::core::Error) -> Self {
        Error::Search(e.to_string())
    }
}

/// quadtune-tune's results.
pub type Result<T, E = Error> = std::result::Result<T, E>;
