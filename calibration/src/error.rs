//! The library's error type. Messages name the file, row (1-based line in the
//! file, comment lines included) and column where that applies, and say how to
//! fix the input.

use std::path::PathBuf;

/// Everything that can go wrong while reading, fitting or writing tables.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// Filesystem error, with the path involved.
    // The cause is part of the message, not an error source: a chain printer would repeat it.
    #[error("{path}: {cause}")]
    Io {
        /// File being read or written.
        path: PathBuf,
        /// Underlying error.
        cause: std::io::Error,
    },

    /// The CSV could not be parsed at all (bad quoting, ragged rows, ...).
    #[error("{file}: CSV error{}: {message}", line.map(|l| format!(" at line {l}")).unwrap_or_default())]
    Csv {
        /// File (or "<input>") being read.
        file: String,
        /// 1-based line, when known.
        line: Option<u64>,
        /// What the CSV parser said.
        message: String,
    },

    /// JSON (de)serialisation failed.
    #[error("{file}: JSON error: {message}")]
    Json {
        /// File being read or written.
        file: String,
        /// What serde_json said.
        message: String,
    },

    /// A required column is absent from the header.
    #[error(
        "{file}: missing column `{column}` (header has: {found}); a strength table needs at least phi, strength_Pa, strength_std_Pa, runs"
    )]
    MissingColumn {
        /// File being read.
        file: String,
        /// Column that was looked for.
        column: String,
        /// Columns that were present, comma separated.
        found: String,
    },

    /// One cell is not acceptable; names row, column and value.
    #[error("{0}")]
    BadValue(Box<CellError>),

    /// The filling-factor filter left no rows.
    #[error(
        "{file}: no rows with {phi_min} <= phi < {phi_max} (the table has {n_total} rows, phi from {data_min} to {data_max}); widen the range (--phi-min/--phi-max) or check the phi column"
    )]
    EmptyRange {
        /// File the data came from.
        file: String,
        /// Lower bound of the filter (inclusive).
        phi_min: f64,
        /// Upper bound of the filter (exclusive).
        phi_max: f64,
        /// Rows before filtering.
        n_total: usize,
        /// Smallest φ in the table.
        data_min: f64,
        /// Largest φ in the table.
        data_max: f64,
    },

    /// Too few (distinct) points for the number of parameters.
    #[error(
        "{file}: the {model} model has {n_params} parameters and needs at least {needed} points with distinct phi to estimate them with uncertainties, but only {available} remain after filtering; add rows or widen the phi range"
    )]
    TooFewPoints {
        /// File the data came from.
        file: String,
        /// Model name.
        model: String,
        /// Number of free parameters.
        n_params: usize,
        /// Points needed.
        needed: usize,
        /// Points (with distinct φ) available.
        available: usize,
    },

    /// Weights are inconsistent (some rows with a zero standard deviation, some without).
    #[error(
        "{file}: line {line}: strength_std_Pa is 0 while other rows have a positive value, so inverse-variance weights are undefined; give this row a standard deviation, drop it, or fit unweighted (--unweighted)"
    )]
    MixedWeights {
        /// File the data came from.
        file: String,
        /// 1-based line of the first row with zero std.
        line: u64,
    },

    /// The optimiser failed or produced a singular problem.
    #[error("{model} fit failed: {message}")]
    FitFailed {
        /// Model name.
        model: String,
        /// What went wrong.
        message: String,
    },

    /// A material table is internally inconsistent.
    #[error("{file}: invalid material table: {message}")]
    BadTable {
        /// File (or "<table>").
        file: String,
        /// What is wrong and where.
        message: String,
    },

    /// Invalid argument (grid specification, option combination).
    #[error("{0}")]
    InvalidArgument(String),
}

impl CalibrationError {
    /// Convenience constructor for [`CalibrationError::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            cause: source,
        }
    }
}

/// A rejected cell of an input file (boxed inside [`CalibrationError::BadValue`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: line {line}, column `{column}`: {problem} (value `{value}`); {fix}")]
pub struct CellError {
    /// File being read ("<input>" for in-memory data).
    pub file: String,
    /// 1-based line in the file.
    pub line: u64,
    /// Column name.
    pub column: String,
    /// Offending text or number.
    pub value: String,
    /// What is wrong with it.
    pub problem: String,
    /// How to fix it.
    pub fix: String,
}

/// Result alias used across the crate.
pub type Result<T, E = CalibrationError> = std::result::Result<T, E>;
