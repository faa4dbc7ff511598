//! Placeholder until the policy hook lands (replaced on merge).
#[derive(Debug, Clone, PartialEq)]
pub struct Hidden {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{0}")]
    Other(String),
}
