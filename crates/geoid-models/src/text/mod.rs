//! Text conditioning: the CLIP tokenizer and the prompt embeddings computed from it once.

pub mod prompts;
pub mod tokenizer;
