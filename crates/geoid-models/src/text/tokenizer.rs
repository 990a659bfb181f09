//! The CLIP tokenizer (byte-level BPE with an end-of-word suffix), as transformers'
//! `CLIPTokenizer` reads a diffusers `tokenizer/` folder: `vocab.json` + `merges.txt`, or the
//! single `tokenizer.json`, with `tokenizer_config.json` and `special_tokens_map.json` for the
//! special tokens and the length.
//! Text conditioning of RGB<->X goes through it, so its ids must be the reference's exactly:
//! they are for text already in Unicode NFC without control characters (the five prompts are
//! ASCII), which transformers' normaliser would otherwise clean first.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use regex::Regex;
use serde_json::Value;

use crate::error::{Error, Result};

const BOS: &str = "<|startoftext|>";
const EOS: &str = "<|endoftext|>";
const END_OF_WORD: &str = "</w>";

/// The files beside the vocabulary that set the special tokens and the length, in the order
/// transformers applies them (the second overrides the first).
pub const SETTINGS_FILES: [&str; 2] = ["tokenizer_config.json", "special_tokens_map.json"];

/// CLIP's pre-tokenizer (the special tokens are cut out before it runs): English
/// contractions, runs of letters, single digits, runs of other non-space characters.
const PATTERN: &str = r"'s|'t|'re|'ve|'m|'ll|'d|\p{L}+|\p{N}|[^\s\p{L}\p{N}]+";

/// A loaded CLIP tokenizer.
#[derive(Debug)]
pub struct ClipTokenizer {
    vocab: HashMap<String, i64>,
    ranks: HashMap<(String, String), usize>,
    byte_symbols: Vec<char>,
    pattern: Regex,
    /// The special tokens' texts and ids (begin, end, padding, unknown).
    specials: Vec<(String, i64)>,
    /// Begin-of-text id.
    pub bos: i64,
    /// End-of-text id (also the unknown token).
    pub eos: i64,
    /// Padding id.
    pub pad: i64,
    /// Id of symbols the vocabulary lacks.
    pub unk: i64,
    /// Length every encoding is padded or truncated to.
    pub max_length: usize,
}

/// The 256 printable characters byte-level BPE writes bytes as (GPT-2's table): printable
/// Latin-1 bytes stand for themselves, the others are moved to 256 and up, in byte order.
fn byte_symbols() -> Vec<char> {
    let printable = |b: u32| (0x21..=0x7e).contains(&b) || (0xa1..=0xac).contains(&b) || b >= 0xae;
    let mut next = 256u32;
    (0u32..256)
        .map(|b| {
            let c = if printable(b) {
                b
            } else {
                next += 1;
                next - 1
            };
            char::from_u32(c).unwrap_or(' ')
        })
        .collect()
}

/// The text of `v` when it is a string, or its `content` when it is an added-token object.
fn token_text(v: &Value) -> Option<&str> {
    v.as_str().or_else(|| v["content"].as_str())
}

impl ClipTokenizer {
    /// Reads the tokenizer in `dir`. The special tokens are read as transformers reads them:
    /// from `tokenizer_config.json`, each overridden by `special_tokens_map.json` where that
    /// names it (the Stable Diffusion 2 tokenizers pad with "!" by the map while their config
    /// says end-of-text), with the ids of added tokens (`tokenizer.json`'s `added_tokens`,
    /// the config's `added_tokens_decoder`) before the vocabulary's. With neither file the
    /// padding and unknown tokens are CLIP's defaults (end-of-text), with a warning.
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let vocab_path = dir.join("vocab.json");
        let json = dir.join("tokenizer.json");
        let (source, (mut vocab, merges)) = if vocab_path.is_file() {
            (vocab_path, read_vocab_and_merges(dir)?)
        } else {
            let read = read_tokenizer_json(&json)?;
            (json.clone(), read)
        };
        if source != json && json.is_file() {
            let v: Value = crate::config::read_json(&json)?;
            add_tokens(&mut vocab, &v["added_tokens"]);
        }
        let settings = SETTINGS_FILES.map(|f| dir.join(f));
        let [config, map] = &settings;
        let config: Value = read_if_there(config)?;
        let map: Value = read_if_there(map)?;
        if config.is_null() && map.is_null() {
            tracing::warn!(
                "{}: neither {} nor {}; padding with {EOS}, CLIP's default",
                dir.display(),
                SETTINGS_FILES[0],
                SETTINGS_FILES[1]
            );
        }
        if let Some(decoder) = config["added_tokens_decoder"].as_object() {
            for (id, t) in decoder {
                if let (Ok(id), Some(text)) = (id.parse::<i64>(), token_text(t)) {
                    vocab.insert(text.to_string(), id);
                }
            }
        }
        let special = |key: &str, default: &str| -> String {
            token_text(&map[key])
                .or_else(|| token_text(&config[key]))
                .unwrap_or(default)
                .to_string()
        };
        let id = |tok: &str, what: &str| -> Result<i64> {
            vocab.get(tok).copied().ok_or_else(|| {
                Error::format(
                    &source,
                    format!("the tokenizer has no {what} token '{tok}': not a CLIP tokenizer"),
                )
            })
        };
        let texts = [
            special("bos_token", BOS),
            special("eos_token", EOS),
            special("pad_token", EOS),
            special("unk_token", EOS),
        ];
        let [bos_text, eos_text, pad_text, unk_text] = &texts;
        let (bos, eos, pad, unk) = (
            id(bos_text, "begin-of-text")?,
            id(eos_text, "end-of-text")?,
            id(pad_text, "padding")?,
            id(unk_text, "unknown")?,
        );
        let mut specials: Vec<(String, i64)> = Vec::new();
        for (text, id) in texts.iter().zip([bos, eos, pad, unk]) {
            if !specials.iter().any(|(s, _)| s == text) {
                specials.push((text.clone(), id));
            }
        }
        let max_length = config["model_max_length"]
            .as_u64()
            .filter(|&n| (2..=4096).contains(&n))
            .unwrap_or(77) as usize;
        let ranks = merges
            .into_iter()
            .enumerate()
            .map(|(rank, pair)| (pair, rank))
            .collect();
        Ok(Self {
            bos,
            eos,
            pad,
            unk,
            specials,
            vocab,
            ranks,
            byte_symbols: byte_symbols(),
            pattern: Regex::new(PATTERN).map_err(|e| Error::Input(e.to_string()))?,
            max_length,
        })
    }

    /// The ids of `text`: begin-of-text, the tokens (truncated to fit), end-of-text, then
    /// padding up to `max_length` - what the reference passes with `padding="max_length"`.
    pub fn encode_padded(&self, text: &str) -> Vec<i64> {
        let mut ids = self.encode(text);
        ids.resize(self.max_length, self.pad);
        ids
    }

    /// The ids of `text` without padding, truncated to `max_length`. The special tokens are
    /// cut out of the raw text first, as transformers does with its added tokens (so with
    /// Stable Diffusion 2's padding token "!", every "!" in a prompt is that token).
    pub fn encode(&self, text: &str) -> Vec<i64> {
        let mut ids = vec![self.bos];
        let mut rest = text;
        while !rest.is_empty() {
            let next = self
                .specials
                .iter()
                .filter_map(|(s, id)| rest.find(s.as_str()).map(|at| (at, s.len(), *id)))
                .min_by_key(|&(at, len, _)| (at, std::cmp::Reverse(len)));
            let (plain, special) = match next {
                Some((at, len, id)) => (&rest[..at], Some((len, id))),
                None => (rest, None),
            };
            self.encode_plain(plain, &mut ids);
            match special {
                Some((len, id)) => {
                    ids.push(id);
                    rest = &rest[plain.len() + len..];
                }
                None => rest = "",
            }
        }
        ids.truncate(self.max_length - 1);
        ids.push(self.eos);
        ids
    }

    /// Lower-cases, pre-tokenises and merges text that holds no special token.
    fn encode_plain(&self, text: &str, ids: &mut Vec<i64>) {
        let lower = text.to_lowercase();
        for m in self.pattern.find_iter(&lower) {
            let symbols: String = m
                .as_str()
                .bytes()
                .map(|b| self.byte_symbols[b as usize])
                .collect();
            ids.extend(
                self.bpe(&symbols)
                    .iter()
                    .map(|t| self.vocab.get(t).copied().unwrap_or(self.unk)),
            );
        }
    }

    /// Byte-pair merges of one pre-token (already in byte symbols): the pair with the lowest
    /// merge rank is joined everywhere, until no pair has a rank.
    fn bpe(&self, token: &str) -> Vec<String> {
        let mut word: Vec<String> = token.chars().map(String::from).collect();
        if let Some(last) = word.last_mut() {
            last.push_str(END_OF_WORD);
        }
        loop {
            let best = word
                .windows(2)
                .filter_map(|p| {
                    self.ranks
                        .get(&(p[0].clone(), p[1].clone()))
                        .map(|&r| (r, p))
                })
                .min_by_key(|&(r, _)| r)
                .map(|(_, p)| (p[0].clone(), p[1].clone()));
            let Some((first, second)) = best else { break };
            let mut merged = Vec::with_capacity(word.len());
            let mut i = 0;
            while i < word.len() {
                if i + 1 < word.len() && word[i] == first && word[i + 1] == second {
                    merged.push(format!("{first}{second}"));
                    i += 2;
                } else {
                    merged.push(word[i].clone());
                    i += 1;
                }
            }
            word = merged;
            if word.len() == 1 {
                break;
            }
        }
        word
    }
}

type VocabAndMerges = (HashMap<String, i64>, Vec<(String, String)>);

fn parse_vocab(path: &Path, v: &Value) -> Result<HashMap<String, i64>> {
    let map = v
        .as_object()
        .ok_or_else(|| Error::format(path, "the vocabulary is not a JSON object"))?;
    map.iter()
        .map(|(k, id)| {
            id.as_i64()
                .map(|id| (k.clone(), id))
                .ok_or_else(|| Error::format(path, format!("token '{k}' has no integer id")))
        })
        .collect()
}

fn parse_merge(path: &Path, line: &str) -> Result<(String, String)> {
    let mut parts = line.split(' ');
    match (parts.next(), parts.next(), parts.next()) {
        (Some(a), Some(b), None) if !a.is_empty() && !b.is_empty() => {
            Ok((a.to_string(), b.to_string()))
        }
        _ => Err(Error::format(
            path,
            format!("merge '{line}' is not two symbols separated by a space"),
        )),
    }
}

fn read_vocab_and_merges(dir: &Path) -> Result<VocabAndMerges> {
    let vocab_path = dir.join("vocab.json");
    let vocab = parse_vocab(&vocab_path, &crate::config::read_json(&vocab_path)?)?;
    let merges_path: PathBuf = dir.join("merges.txt");
    let text = std::fs::read_to_string(&merges_path).map_err(|e| Error::io(&merges_path, e))?;
    let merges = text
        .lines()
        .filter(|l| !l.is_empty() && !l.starts_with("#version"))
        .map(|l| parse_merge(&merges_path, l))
        .collect::<Result<_>>()?;
    Ok((vocab, merges))
}

/// The JSON at `path`, or null when there is no such file.
fn read_if_there(path: &Path) -> Result<Value> {
    if path.is_file() {
        crate::config::read_json(path)
    } else {
        Ok(Value::Null)
    }
}

/// Enters `tokenizer.json`'s `added_tokens` into `vocab`; their ids win, as in transformers.
fn add_tokens(vocab: &mut HashMap<String, i64>, added: &Value) {
    for t in added.as_array().into_iter().flatten() {
        if let (Some(c), Some(id)) = (t["content"].as_str(), t["id"].as_i64()) {
            vocab.insert(c.to_string(), id);
        }
    }
}

fn read_tokenizer_json(path: &Path) -> Result<VocabAndMerges> {
    let v: Value = crate::config::read_json(path)?;
    let mut vocab = parse_vocab(path, &v["model"]["vocab"])?;
    add_tokens(&mut vocab, &v["added_tokens"]);
    let merges = v["model"]["merges"]
        .as_array()
        .ok_or_else(|| Error::format(path, "has no model.merges list: not a BPE tokenizer"))?
        .iter()
        .map(|m| match m {
            Value::String(s) => parse_merge(path, s),
            Value::Array(pair) if pair.len() == 2 => match (pair[0].as_str(), pair[1].as_str()) {
                (Some(a), Some(b)) => Ok((a.to_string(), b.to_string())),
                _ => Err(Error::format(path, "a merge pair is not two strings")),
            },
            _ => Err(Error::format(path, format!("merge {m} is not understood"))),
        })
        .collect::<Result<_>>()?;
    Ok((vocab, merges))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_symbols_follow_the_gpt2_table() {
        let s = byte_symbols();
        assert_eq!(s.len(), 256);
        assert_eq!(s[b'a' as usize], 'a');
        assert_eq!(s[b'!' as usize], '!');
        // Space (0x20) is the 33rd non-printable byte: 0x00..0x20 take 256..288.
        assert_eq!(s[b' ' as usize] as u32, 256 + 32);
        assert_eq!(s[0] as u32, 256);
        assert_eq!(s[0xad] as u32, 256 + 33 + 34);
    }

    fn toy(dir: &Path) {
        // Byte symbols a, b, c with and without </w>, the specials, and merges a+b then ab+c</w>.
        let vocab = serde_json::json!({
            "!": 0, "a": 1, "b": 2, "c": 3, "a</w>": 4, "b</w>": 5, "c</w>": 6, "ab": 7, "abc</w>": 8,
            "<|startoftext|>": 9, "<|endoftext|>": 10
        });
        std::fs::write(dir.join("vocab.json"), vocab.to_string()).unwrap();
        std::fs::write(dir.join("merges.txt"), "#version: 0.2\na b\nab c</w>\n").unwrap();
        std::fs::write(
            dir.join("tokenizer_config.json"),
            r#"{"pad_token": "!", "model_max_length": 6}"#,
        )
        .unwrap();
    }

    #[test]
    fn merges_apply_by_rank_and_padding_and_truncation_keep_the_specials() {
        let d = tempfile::tempdir().unwrap();
        toy(d.path());
        let t = ClipTokenizer::from_dir(d.path()).unwrap();
        assert_eq!((t.bos, t.eos, t.pad, t.max_length), (9, 10, 0, 6));
        // "ABC" -> "abc" -> a b c</w> -> ab c</w> -> abc</w>; "ba" has no merge: b a</w>.
        assert_eq!(t.encode_padded("  ABC\tba "), [9, 8, 2, 4, 10, 0]);
        // The padding token "!" is cut out of the text before the pre-tokenizer (which would
        // keep "a!" apart anyway) and before lower-casing: "<|endoftext|>" stays special.
        assert_eq!(t.encode("a!<|endoftext|>"), [9, 4, 0, 10, 10]);
        // Unknown symbols ('d') map to the unknown token, CLIP's end-of-text by default.
        assert_eq!(t.encode("d"), [9, 10, 10]);
        // Five words of one token each: truncated to 4 + BOS + EOS = 6.
        assert_eq!(t.encode_padded("a b c a b"), [9, 4, 5, 6, 4, 10]);
    }

    /// The Stable Diffusion 2 pair as published: the config pads with end-of-text, the map
    /// with "!". transformers 5.27.1 (`CLIPTokenizer.from_pretrained` on such a folder) pads
    /// with "!" (id 0); without the map, with end-of-text (49407 in CLIP's vocabulary).
    #[test]
    fn the_special_tokens_map_overrides_the_config_as_in_transformers() {
        let d = tempfile::tempdir().unwrap();
        toy(d.path());
        let config = r#"{"pad_token": "<|endoftext|>", "model_max_length": 6,
            "unk_token": {"__type": "AddedToken", "content": "<|endoftext|>"}}"#;
        std::fs::write(d.path().join("tokenizer_config.json"), config).unwrap();
        let t = ClipTokenizer::from_dir(d.path()).unwrap();
        assert_eq!((t.pad, t.unk), (10, 10));
        assert_eq!(t.encode_padded("a"), [9, 4, 10, 10, 10, 10]);
        let map =
            r#"{"pad_token": "!", "unk_token": {"content": "<|endoftext|>", "lstrip": false}}"#;
        std::fs::write(d.path().join("special_tokens_map.json"), map).unwrap();
        let t = ClipTokenizer::from_dir(d.path()).unwrap();
        assert_eq!((t.pad, t.unk), (0, 10));
        assert_eq!(t.encode_padded("a"), [9, 4, 10, 0, 0, 0]);
    }

    /// Added tokens take their ids from `tokenizer.json` or the config's
    /// `added_tokens_decoder`, even beside `vocab.json`, so a padding token the vocabulary
    /// lacks is found.
    #[test]
    fn added_tokens_give_the_special_tokens_their_ids() {
        let d = tempfile::tempdir().unwrap();
        toy(d.path());
        let config = r#"{"pad_token": "<pad>", "model_max_length": 6,
            "added_tokens_decoder": {"11": {"content": "<pad>", "special": true}}}"#;
        std::fs::write(d.path().join("tokenizer_config.json"), config).unwrap();
        let t = ClipTokenizer::from_dir(d.path()).unwrap();
        assert_eq!(t.pad, 11);
        let tokenizer_json =
            r#"{"added_tokens": [{"id": 12, "content": "<pad>", "special": true}]}"#;
        std::fs::write(d.path().join("tokenizer.json"), tokenizer_json).unwrap();
        std::fs::write(
            d.path().join("tokenizer_config.json"),
            r#"{"pad_token": "<pad>"}"#,
        )
        .unwrap();
        let t = ClipTokenizer::from_dir(d.path()).unwrap();
        assert_eq!((t.pad, t.max_length), (12, 77));
    }

    #[test]
    fn a_folder_without_the_special_tokens_is_not_clip() {
        let d = tempfile::tempdir().unwrap();
        toy(d.path());
        std::fs::write(d.path().join("vocab.json"), r#"{"a": 0}"#).unwrap();
        let msg = ClipTokenizer::from_dir(d.path()).unwrap_err().to_string();
        assert!(
            msg.contains("vocab.json") && msg.contains("<|startoftext|>"),
            "{msg}"
        );
    }
}
