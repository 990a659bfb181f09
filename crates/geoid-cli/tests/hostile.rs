//! The bad-input corpus of the engine-free commands (issue 18): every case builds one hostile
//! input from a small synthetic scene, runs a command on it, and asserts the exit code (1 a
//! refused input, 2 a command line clap refused, 0 where the input is legal and only warned
//! about), the words of the message (naming the file and the problem), and that no file that
//! was there before the command - every input - was changed. The model commands' cases are in
//! `hostile_models.rs`.

mod common;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use common::{copy_dir, crc32, ok};
use serde_json::{json, Value};

/// The scene every case starts from: 3 views at 32 x 24 (geometry and predictions), the
/// predictions and truth also as folders, photos, and its consensus `c.safetensors`.
fn base() -> &'static Path {
    static BASE: OnceLock<tempfile::TempDir> = OnceLock::new();
    BASE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().to_str().unwrap();
        ok(&[
            "synth",
            "--out",
            d,
            "--views",
            "3",
            "--width",
            "32",
            "--height",
            "24",
            "--pred-width",
            "32",
            "--pred-height",
            "24",
            "--folders",
            "--photos",
            "-q",
        ]);
        ok(&[
            "consensus",
            "--geometry",
            &format!("{d}/geometry.safetensors"),
            "--predictions",
            &format!("{d}/predictions.safetensors"),
            "--out",
            &format!("{d}/c.safetensors"),
            "-q",
        ]);
        ok(&[
            "export",
            "colmap",
            "--geometry",
            &format!("{d}/geometry.safetensors"),
            "--out",
            &format!("{d}/ws/sparse"),
            "-q",
        ]);
        // The export writes the binary model too, which the reader prefers; the text cases
        // below edit the text one.
        for f in ["cameras.bin", "images.bin", "points3D.bin"] {
            std::fs::remove_file(dir.path().join("ws/sparse").join(f)).unwrap();
        }
        dir
    })
    .path()
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let t = std::fs::symlink_metadata(&p).unwrap().file_type();
            if t.is_dir() {
                stack.push(p);
            } else if t.is_file() {
                files.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    files
}

/// A safetensors file's header and data.
fn st_read(p: &Path) -> (Value, Vec<u8>) {
    let b = std::fs::read(p).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    (
        serde_json::from_slice(&b[8..8 + n]).unwrap(),
        b[8 + n..].to_vec(),
    )
}

fn st_write(p: &Path, header: &Value, data: &[u8]) {
    let h = header.to_string();
    let mut b = (h.len() as u64).to_le_bytes().to_vec();
    b.extend_from_slice(h.as_bytes());
    b.extend_from_slice(data);
    std::fs::write(p, b).unwrap();
}

/// Edits the safetensors file `rel` of the case folder.
fn st_edit(d: &Path, rel: &str, f: impl Fn(&mut Value, &mut Vec<u8>)) {
    let p = d.join(rel);
    let (mut h, mut data) = st_read(&p);
    f(&mut h, &mut data);
    st_write(&p, &h, &data);
}

/// The f32 values of tensor `name`, edited by `f`.
fn f32_edit(h: &Value, data: &mut [u8], name: &str, f: impl Fn(&mut [f32])) {
    let o = &h[name]["data_offsets"];
    let (b, e) = (
        o[0].as_u64().unwrap() as usize,
        o[1].as_u64().unwrap() as usize,
    );
    let mut v: Vec<f32> = data[b..e]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    f(&mut v);
    for (c, x) in data[b..e].chunks_exact_mut(4).zip(v) {
        c.copy_from_slice(&x.to_le_bytes());
    }
}

/// A PNG that declares `w x h` gray pixels and holds a few hundred bytes: a decompression bomb
/// as far as the header goes.
fn png_declaring(w: u32, h: u32) -> Vec<u8> {
    let chunk = |t: &[u8], body: &[u8]| {
        let mut c = (body.len() as u32).to_be_bytes().to_vec();
        let mut tb = t.to_vec();
        tb.extend_from_slice(body);
        c.extend_from_slice(&tb);
        c.extend_from_slice(&crc32(&tb).to_be_bytes());
        c
    };
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    // A stored (uncompressed) deflate block of 100 zero bytes.
    let mut idat = vec![0x78, 0x01, 0x01, 100, 0, !100, 0xff];
    idat.extend_from_slice(&[0; 100]);
    idat.extend_from_slice(&[0, 0, 0, 1]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(b"IDAT", &idat));
    png.extend(chunk(b"IEND", &[]));
    png
}

/// A small JPEG whose frame header claims `w x h`.
fn jpeg_declaring(w: u16, h: u16) -> Vec<u8> {
    let mut out = Vec::new();
    jpeg_encoder::Encoder::new(&mut out, 90)
        .encode(&[128u8; 8 * 8 * 3], 8, 8, jpeg_encoder::ColorType::Rgb)
        .unwrap();
    let sof = out.windows(2).position(|p| p == [0xff, 0xc0]).unwrap();
    out[sof + 5..sof + 7].copy_from_slice(&h.to_be_bytes());
    out[sof + 7..sof + 9].copy_from_slice(&w.to_be_bytes());
    out
}

/// An .npy file of f32 `data` in `shape` (or i64 with `int`).
fn npy(shape: &[usize], int: bool) -> Vec<u8> {
    let n: usize = shape.iter().product();
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let descr = if int { "<i8" } else { "<f4" };
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({},), }}",
        dims.join(", ")
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    let item = if int { 8 } else { 4 };
    b.extend(std::iter::repeat_n(0u8, n * item));
    b
}

fn npz(path: &Path, entries: &[(&str, Vec<u8>)]) {
    let mut z = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    for (name, bytes) in entries {
        z.start_file(*name, zip::write::SimpleFileOptions::default())
            .unwrap();
        z.write_all(bytes).unwrap();
    }
    z.finish().unwrap();
}

/// A VGGT predictions.npz of 2 views at 8 x 8 with `world_points_conf` `conf_shape`.
fn vggt_npz(path: &Path, conf_shape: &[usize], int_points: bool) {
    npz(
        path,
        &[
            ("world_points.npy", npy(&[2, 8, 8, 3], int_points)),
            ("world_points_conf.npy", npy(conf_shape, false)),
            ("depth.npy", npy(&[2, 8, 8, 1], false)),
            ("depth_conf.npy", npy(&[2, 8, 8], false)),
            ("extrinsic.npy", npy(&[2, 3, 4], false)),
            ("intrinsic.npy", npy(&[2, 3, 3], false)),
        ],
    );
}

fn edit_text(p: &Path, f: impl Fn(&str) -> String) {
    let t = std::fs::read_to_string(p).unwrap();
    std::fs::write(p, f(&t)).unwrap();
}

type Setup = Box<dyn Fn(&Path)>;

struct Case {
    name: &'static str,
    setup: Setup,
    /// The command line; `D/` stands for the case folder.
    args: Vec<&'static str>,
    code: i32,
    /// Words the message must hold (`D/` again the case folder).
    needles: Vec<&'static str>,
}

fn case(
    name: &'static str,
    setup: impl Fn(&Path) + 'static,
    args: &[&'static str],
    code: i32,
    needles: &[&'static str],
) -> Case {
    Case {
        name,
        setup: Box::new(setup),
        args: args.to_vec(),
        code,
        needles: needles.to_vec(),
    }
}

fn nothing(_: &Path) {}

fn write(rel: &'static str, bytes: &'static [u8]) -> impl Fn(&Path) {
    move |d: &Path| {
        let p = d.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}

const G: &str = "D/geometry.safetensors";
const P: &str = "D/predictions.safetensors";
const OUT: &str = "D/out/c.safetensors";

/// `geoid consensus` with the geometry and predictions given, into OUT.
fn cons(geometry: &'static str, predictions: &'static str) -> Vec<&'static str> {
    vec![
        "consensus",
        "--geometry",
        geometry,
        "--predictions",
        predictions,
        "--out",
        OUT,
        "-q",
    ]
}

fn with(mut a: Vec<&'static str>, extra: &[&'static str]) -> Vec<&'static str> {
    a.extend_from_slice(extra);
    a
}

fn consensus_cases() -> Vec<Case> {
    let c = || cons(G, P);
    vec![
        case("geometry missing", nothing, &cons("D/nope.safetensors", P), 1,
            &["D/nope.safetensors", "no such geometry file or COLMAP model folder"]),
        case("geometry of 4 bytes", write("g.safetensors", b"junk"), &cons("D/g.safetensors", P), 1,
            &["D/g.safetensors", "not a safetensors file: shorter than its 8-byte header length"]),
        case("geometry cut in half", |d| {
            let p = d.join("geometry.safetensors");
            let b = std::fs::read(&p).unwrap();
            std::fs::write(&p, &b[..b.len() / 2]).unwrap();
        }, &c(), 1, &["D/geometry.safetensors", "data_offsets do not match its shape or lie outside the file"]),
        case("geometry header length past the file", |d| {
            let mut b = (1u64 << 40).to_le_bytes().to_vec();
            b.extend_from_slice(b"{}");
            std::fs::write(d.join("g.safetensors"), b).unwrap();
        }, &cons("D/g.safetensors", P), 1, &["the header length does not fit the file"]),
        case("geometry header not JSON", |d| {
            let mut b = 4u64.to_le_bytes().to_vec();
            b.extend_from_slice(b"{{{{");
            std::fs::write(d.join("g.safetensors"), b).unwrap();
        }, &cons("D/g.safetensors", P), 1, &["D/g.safetensors", "safetensors header is not JSON"]),
        case("geometry tensor of an unknown dtype", |d| st_edit(d, "geometry.safetensors", |h, _| {
            h["depth"]["dtype"] = json!("Q8");
        }), &c(), 1, &["tensor `depth`: unsupported dtype Q8"]),
        case("geometry tensors overlapping", |d| st_edit(d, "geometry.safetensors", |h, _| {
            let depth = h["depth"].clone();
            h["depth_conf"] = depth;
        }), &c(), 1, &["D/geometry.safetensors", "overlaps the tensor before it"]),
        case("geometry bytes after the last tensor", |d| st_edit(d, "geometry.safetensors", |_, data| {
            data.extend_from_slice(&[0; 16]);
        }), &c(), 1, &["16 bytes after the last tensor's data"]),
        case("geometry without world_points", |d| st_edit(d, "geometry.safetensors", |h, _| {
            let t = h.as_object_mut().unwrap().remove("world_points").unwrap();
            h["xworld_points"] = t;
        }), &c(), 1, &["D/geometry.safetensors", "has no tensor `world_points`"]),
        case("geometry depth of the wrong shape", |d| st_edit(d, "geometry.safetensors", |h, _| {
            h["depth"]["shape"] = json!([3, 2, 384]);
        }), &c(), 1, &["tensor `depth` has shape [3, 2, 384], expected [3, 24, 32]"]),
        case("geometry camera with NaN", |d| st_edit(d, "geometry.safetensors", |h, data| {
            f32_edit(h, data, "extrinsic", |v| v[0] = f32::NAN);
        }), &c(), 1, &["camera of view `img_000` has non-finite entries"]),
        case("geometry camera R scaled x1000", |d| st_edit(d, "geometry.safetensors", |h, data| {
            f32_edit(h, data, "extrinsic", |v| {
                for r in 0..3 {
                    for k in 0..3 {
                        v[r * 4 + k] *= 1000.0;
                    }
                }
            });
        }), &c(), 1, &["camera of view `img_000`", "is not a rotation"]),
        case("geometry camera R mirrored", |d| st_edit(d, "geometry.safetensors", |h, data| {
            f32_edit(h, data, "extrinsic", |v| v[..3].iter_mut().for_each(|x| *x = -*x));
        }), &c(), 1, &["is not a rotation", "det R = -1"]),
        case("geometry of zero views", |d| st_edit(d, "geometry.safetensors", |h, data| {
            for (k, t) in h.as_object_mut().unwrap() {
                if k != "__metadata__" {
                    let mut shape = t["shape"].as_array().unwrap().clone();
                    shape[0] = json!(0);
                    *t = json!({"dtype": t["dtype"].clone(), "shape": shape, "data_offsets": [0, 0]});
                }
            }
            h["__metadata__"]["views"] = json!("[]");
            data.clear();
        }), &c(), 1, &["consensus needs at least 2 views to compare, the geometry has 0"]),
        case("geometry views metadata not JSON", |d| st_edit(d, "geometry.safetensors", |h, _| {
            h["__metadata__"]["views"] = json!("not json");
        }), &c(), 1, &["D/geometry.safetensors", "`views` is not a list of {name"]),
        case("geometry a FIFO", |d| {
            let fifo = d.join("fifo");
            assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        }, &cons("D/fifo", P), 1, &["D/fifo", "not a regular file or folder (a pipe, device or socket)"]),
        case("geometry /dev/zero", nothing, &cons("/dev/zero", P), 1,
            &["/dev/zero", "not a regular file or folder"]),
        case("geometry a folder without a COLMAP model", |d| std::fs::create_dir(d.join("empty")).unwrap(),
            &cons("D/empty", P), 1, &["D/empty", "no COLMAP model here"]),
        case("predictions missing", nothing, &cons(G, "D/nope.safetensors"), 1,
            &["D/nope.safetensors: No such file or directory (os error 2); expected a predictions folder or a .safetensors file"]),
        case("predictions of 4 bytes", write("p.safetensors", b"junk"), &cons(G, "D/p.safetensors"), 1,
            &["D/p.safetensors", "not a safetensors file"]),
        case("predictions are the geometry", nothing, &cons(G, G), 1,
            &["D/geometry.safetensors", "holds none of the tensors `albedo`, `roughness`, `metallic`"]),
        case("predictions folder with a corrupt EXR", write("predictions/img_001/albedo.exr", b"not exr"),
            &cons(G, "D/predictions"), 1, &["D/predictions/img_001/albedo.exr", "not a readable OpenEXR file"]),
        case("predictions folder views.json cut", write("predictions/views.json", b"{"),
            &cons(G, "D/predictions"), 1, &["D/predictions/views.json", "`views` is not a list"]),
        case("predictions folder without a listed view", |d| {
            std::fs::remove_dir_all(d.join("predictions/img_001")).unwrap();
        }, &cons(G, "D/predictions"), 1, &["lists view(s) [\"img_001\"] but the folder has no subfolder"]),
        case("output over the predictions file", nothing,
            &["consensus", "--geometry", G, "--predictions", P, "--out", P], 1,
            &["D/predictions.safetensors: the output would overwrite an input (it is an input)"]),
        case("output inside the predictions folder", nothing,
            &["consensus", "--geometry", G, "--predictions", "D/predictions", "--out", "D/predictions/c.safetensors"], 1,
            &["it lies inside the input folder D/predictions"]),
        case("output around the predictions (their folder)", nothing,
            &["consensus", "--geometry", G, "--predictions", "D/predictions/views.json", "--out", "D/predictions"], 1,
            &["the output would overwrite an input"]),
        case("output ending in .json", nothing,
            &["consensus", "--geometry", G, "--predictions", P, "--out", "D/c.json"], 1,
            &["so the output must not end in `.json`"]),
        case("negative voxel size", nothing, &with(c(), &["--voxel-size=-1"]), 1, &["--voxel-size"]),
        case("voxel size far too small (warned, empty consensus)", nothing, &with(c(), &["--voxel-size", "1e-30"]), 0,
            &["1497 of 1497 points fall outside the voxel grid at a voxel size of 1e-30"]),
        case("predictions with every albedo NaN (warned)", |d| st_edit(d, "predictions.safetensors", |h, data| {
            f32_edit(h, data, "albedo", |v| v.fill(f32::NAN));
        }), &c(), 0, &["no albedo targets although"]),
        case("tau_c above 1", nothing, &with(c(), &["--tau-c", "2"]), 1, &["--tau-c 2: a quantile must lie in [0, 1]"]),
        case("holdout 1.5", nothing, &with(c(), &["--holdout", "1.5"]), 1, &["--holdout must lie in [0, 1)"]),
        case("n_min 0", nothing, &with(c(), &["--n-min", "0"]), 1, &["--n-min and the NN sample size must be at least 1"]),
        case("unknown target form", nothing, &with(c(), &["--targets", "bogus"]), 2,
            &["invalid value 'bogus' for '--targets <FORM>'", "(pixel, voxel)"]),
        case("an option that does not exist", nothing, &with(c(), &["--bogus"]), 2, &["unexpected argument '--bogus'"]),
        case("no arguments", nothing, &["consensus"], 2, &["required arguments were not provided", "--geometry"]),
    ]
}

fn npz_and_colmap_cases() -> Vec<Case> {
    vec![
        case("npz not a zip", write("predictions.npz", b"PK junk"), &cons("D/predictions.npz", P), 1,
            &["D/predictions.npz", "not a readable .npz (zip) archive"]),
        case("npz without the VGGT arrays", |d| {
            npz(&d.join("predictions.npz"), &[("depth.npy", npy(&[2, 8, 8, 1], false))]);
        }, &cons("D/predictions.npz", P), 1, &["has no array `depth_conf`", "(this one holds: depth)"]),
        case("npz with an array of the wrong shape", |d| {
            vggt_npz(&d.join("predictions.npz"), &[2, 8, 9], false);
        }, &cons("D/predictions.npz", P), 1, &["array `world_points_conf` has shape [2, 8, 9], expected [2, 8, 8]"]),
        case("npz with an .npy whose header is garbage", |d| {
            npz(&d.join("predictions.npz"), &[("depth_conf.npy", b"\x93NUMPY\x01\x00garbage".to_vec())]);
        }, &cons("D/predictions.npz", P), 1, &["D/predictions.npz", "depth_conf"]),
        case("npz with all-zero cameras", |d| {
            vggt_npz(&d.join("predictions.npz"), &[2, 8, 8], false);
        }, &cons("D/predictions.npz", P), 1, &["camera of view `view_000` has non-finite entries, a focal length <= 0"]),
        case("COLMAP camera line with a bad width", |d| {
            edit_text(&d.join("ws/sparse/cameras.txt"), |t| t.replace("PINHOLE", "PINHOLE x"));
        }, &cons("D/ws/sparse", P), 1, &["D/ws/sparse/cameras.txt: line 4: bad WIDTH"]),
        case("COLMAP camera of an unknown model", |d| {
            edit_text(&d.join("ws/sparse/cameras.txt"), |t| t.replace("PINHOLE", "FISHEYE_WEIRD"));
        }, &cons("D/ws/sparse", P), 1, &["line 4: unknown camera model"]),
        case("COLMAP image of a camera not listed", |d| {
            edit_text(&d.join("ws/sparse/images.txt"), |t| {
                t.lines()
                    .map(|l| {
                        let parts: Vec<&str> = l.split(' ').collect();
                        if parts.len() == 10 && parts[9].ends_with(".png") {
                            let mut p = parts.clone();
                            p[8] = "99";
                            p.join(" ")
                        } else {
                            l.to_string()
                        }
                    })
                    .collect::<Vec<_>>()
                    .join("\n")
            });
        }, &cons("D/ws/sparse", P), 1, &["image `img_000.png` uses camera 99, which", "cameras.txt does not list"]),
        case("COLMAP depth map cut", |d| {
            let p = d.join("ws/stereo/depth_maps/img_000.png.geometric.bin");
            let b = std::fs::read(&p).unwrap();
            std::fs::write(&p, &b[..b.len() / 2]).unwrap();
        }, &cons("D/ws/sparse", P), 1, &["img_000.png.geometric.bin: depth map header says 32x24, which needs 3072 data bytes"]),
        case("COLMAP depth map header garbage", |d| {
            let p = d.join("ws/stereo/depth_maps/img_000.png.geometric.bin");
            let b = std::fs::read(&p).unwrap();
            let mut x = b"abc&def&1&".to_vec();
            x.extend_from_slice(&b[20..]);
            std::fs::write(&p, x).unwrap();
        }, &cons("D/ws/sparse", P), 1, &["not a COLMAP depth map: it does not start with `width&height&channels&`"]),
        case("COLMAP depth map missing", |d| {
            std::fs::remove_file(d.join("ws/stereo/depth_maps/img_000.png.geometric.bin")).unwrap();
        }, &cons("D/ws/sparse", P), 1, &["no depth map for image `img_000.png`"]),
    ]
}

fn eval_export_and_other_cases() -> Vec<Case> {
    let e = || {
        vec![
            "eval",
            "--consensus",
            "D/c.safetensors",
            "--predictions",
            P,
            "-q",
        ]
    };
    let x = || {
        vec![
            "export",
            "colmap",
            "--geometry",
            G,
            "--out",
            "D/x/sparse",
            "-q",
        ]
    };
    vec![
        case("consensus of 4 bytes", write("c.safetensors", b"junk"), &e(), 1,
            &["D/c.safetensors", "not a safetensors file"]),
        case("consensus is a geometry file", nothing,
            &["eval", "--consensus", G, "--predictions", P], 1,
            &["D/geometry.safetensors: is not a consensus file", "make one with `geoid consensus`"]),
        case("consensus target pixel off the grid", |d| st_edit(d, "c.safetensors", |h, data| {
            // Integer pixels are stored as u16 (format 2), others as f32: either way, far out.
            let name = "albedo_target_pixel";
            if h[name]["dtype"] == "U16" {
                let b = h[name]["data_offsets"][0].as_u64().unwrap() as usize;
                data[b..b + 2].copy_from_slice(&60000u16.to_le_bytes());
            } else {
                f32_edit(h, data, name, |v| v[0] = f32::NAN);
            }
        }), &e(), 1, &["D/c.safetensors: is inconsistent: a albedo target of view `img_000` lies at pixel (", "off its grid or not a number"]),
        case("consensus of a future format", |d| st_edit(d, "c.safetensors", |h, _| {
            h["__metadata__"]["format"] = json!("geoid-consensus-9");
        }), &e(), 1, &["is not a consensus file"]),
        case("eval JSON over an input", nothing, &with(e(), &["--json", P]), 1,
            &["the output would overwrite an input"]),
        case("eval truth that is a geometry", nothing, &with(e(), &["--gt", G]), 1,
            &["D/geometry.safetensors: holds none of the tensors"]),
        case("eval unknown voxel set", nothing, &with(e(), &["--voxels", "bogus"]), 2,
            &["unknown voxel set `bogus` (heldout, all)"]),
        case("export over its geometry", nothing, &["export", "ply", "--geometry", G, "--out", G], 1,
            &["the output would overwrite an input"]),
        case("export photos missing a view", |d| std::fs::remove_file(d.join("images/img_001.png")).unwrap(),
            &with(x(), &["--images", "D/images"]), 1, &["D/images: no image named img_001 for the geometry's view"]),
        case("export photo that is not a PNG", write("images/img_001.png", b"garbage"),
            &with(x(), &["--images", "D/images"]), 1, &["D/images/img_001.png: not a readable PNG"]),
        case("export photo that is a PNG bomb", |d| {
            std::fs::write(d.join("images/img_001.png"), png_declaring(20000, 20000)).unwrap();
        }, &with(x(), &["--images", "D/images"]), 1,
            &["img_001.png: declares 20000 x 20000 = 400.0 million pixels, over the limit of 100.0 million", "--max-pixels 400000000"]),
        case("export photo bomb past a raised limit is still cut short", |d| {
            std::fs::write(d.join("images/img_001.png"), png_declaring(20000, 20000)).unwrap();
        }, &with(x(), &["--images", "D/images", "--max-pixels", "500000000"]), 1,
            &["img_001.png: PNG image data is unreadable"]),
        case("export photo that is a JPEG bomb", |d| {
            std::fs::remove_file(d.join("images/img_001.png")).unwrap();
            std::fs::write(d.join("images/img_001.jpg"), jpeg_declaring(12000, 12000)).unwrap();
        }, &with(x(), &["--images", "D/images"]), 1, &["img_001.jpg: declares 12000 x 12000 = 144.0 million pixels"]),
        case("export photos folder empty", |d| {
            for f in std::fs::read_dir(d.join("images")).unwrap() {
                std::fs::remove_file(f.unwrap().path()).unwrap();
            }
        }, &with(x(), &["--images", "D/images"]), 1, &["D/images: no images (.png, .jpg, .jpeg, .exr) in this folder"]),
        case("export confidence quantile 2", nothing, &with(x(), &["--conf-quantile", "2"]), 1,
            &["confidence quantile 2: a quantile must lie in [0, 1]"]),
        case("synth of zero views", nothing, &["synth", "--out", "D/s0", "--views", "0"], 1,
            &["--views must be at least 1"]),
        case("synth of a 0-pixel grid", nothing, &["synth", "--out", "D/s0", "--width", "0"], 1,
            &["grids must be at least 2x2"]),
        case("synth into a file", nothing, &["synth", "--out", G], 1,
            &["D/geometry.safetensors: File exists (os error 17)"]),
        case("scene folder missing", nothing, &["scene", "--scene", "D/noscene", "--out", "D/so"], 1,
            &["D/noscene/scene.json: missing: a scene folder needs scene.json"]),
    ]
}

#[test]
fn every_bad_input_is_refused_by_name_and_no_input_is_touched() {
    let cases: Vec<Case> = consensus_cases()
        .into_iter()
        .chain(npz_and_colmap_cases())
        .chain(eval_export_and_other_cases())
        .collect();
    assert!(cases.len() >= 60, "{} cases", cases.len());
    let mut failures = Vec::new();
    for c in &cases {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        copy_dir(base(), d);
        (c.setup)(d);
        let before = snapshot(d);
        let dstr = format!("{}/", d.display());
        let args: Vec<String> = c.args.iter().map(|a| a.replace("D/", &dstr)).collect();
        let out = Command::new(env!("CARGO_BIN_EXE_geoid"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).replace(&dstr, "D/");
        let mut wrong = Vec::new();
        if out.status.code() != Some(c.code) {
            wrong.push(format!("exit {:?}, expected {}", out.status.code(), c.code));
        }
        for n in &c.needles {
            if !stderr.contains(n) {
                wrong.push(format!("no `{n}`"));
            }
        }
        if stderr.contains("panicked") {
            wrong.push("a panic".into());
        }
        let after = snapshot(d);
        for (p, bytes) in &before {
            if after.get(p) != Some(bytes) {
                wrong.push(format!("{} was changed or removed", p.display()));
            }
        }
        println!("{}: exit {:?}", c.name, out.status.code());
        if !wrong.is_empty() {
            failures.push(format!(
                "{}: {}\n  stderr: {stderr}",
                c.name,
                wrong.join("; ")
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}
