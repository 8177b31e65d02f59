//! The error of the benchmarks that run the real pipeline (`e2e`,
//! `networks`): what the run was doing, and the stage's own error below it.

/// Any stage's error, boxed (the stages' error types differ).
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why a benchmark run stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A stage failed while the run did `context` (e.g. "loading …").
    #[error("{context}")]
    Context {
        context: String,
        #[source]
        source: BoxError,
    },
    /// A stage's error, or a step's of the caller's (`e2e::Steps`), as it is.
    #[error(transparent)]
    Other(BoxError),
    /// The run could not go on (e.g. no query could be answered).
    #[error("{0}")]
    Failed(String),
}

/// A stage's error as it is.
pub(crate) fn other(e: impl Into<BoxError>) -> RunError {
    RunError::Other(e.into())
}

/// `.context(…)` for the stages' results, as `anyhow` has it.
pub(crate) trait Context<T> {
    fn context_with(self, f: impl FnOnce() -> String) -> Result<T, RunError>;
}

impl<T, E: Into<BoxError>> Context<T> for Result<T, E> {
    fn context_with(self, f: impl FnOnce() -> String) -> Result<T, RunError> {
        self.map_err(|e| RunError::Context {
            context: f(),
            source: e.into(),
        })
    }
}
