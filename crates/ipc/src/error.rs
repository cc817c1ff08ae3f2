//! The one error of the iceoryx2 layer, shared by every module that opens or uses a port.

/// A failure of the iceoryx2 layer: what was being done, and iceoryx2's own error (kept as its
/// type, so a caller can downcast it).
#[derive(Debug, thiserror::Error)]
#[error("{what}: {source}")]
pub struct PortError {
    /// The operation.
    pub what: String,
    /// The error behind it.
    #[source]
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

impl PortError {
    /// `source` while doing `what`.
    pub fn new(
        what: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Self {
            what: what.into(),
            source: Box::new(source),
        }
    }
}
