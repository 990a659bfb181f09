"""The reference side of `geoid bench diffusion`: diffusers' UNet2DConditionModel (Marigold IID's
12 -> 8 channel SD2 configuration) and the SD2 AutoencoderKL with random weights, timed on the
same shapes, precisions and device, printed and written as the same JSON rows.

    python scripts/bench/diffusers_bench.py --sizes 512 --batches 1 --runs 5 --json out.json
"""
import argparse
import json
import statistics
import time

import torch
from diffusers import AutoencoderKL, UNet2DConditionModel

UNET = dict(
    in_channels=12,
    out_channels=8,
    block_out_channels=(320, 640, 1280, 1280),
    attention_head_dim=(5, 10, 20, 20),
    cross_attention_dim=1024,
    use_linear_projection=True,
    layers_per_block=2,
)
VAE = dict(
    block_out_channels=(128, 256, 512, 512),
    down_block_types=("DownEncoderBlock2D",) * 4,
    up_block_types=("UpDecoderBlock2D",) * 4,
    layers_per_block=2,
    latent_channels=4,
)
DTYPES = {"f32": torch.float32, "f16": torch.float16, "bf16": torch.bfloat16}


def timed(device, runs, fn):
    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    fn()
    sync()
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        sync()
        out.append(time.perf_counter() - t)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="512")
    ap.add_argument("--batches", default="1")
    ap.add_argument("--precisions", default="f32")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--only", default="both", choices=["unet", "vae", "both"])
    ap.add_argument("--json")
    a = ap.parse_args()
    device = torch.device(a.device)
    torch.manual_seed(0)
    rows = []
    for p in a.precisions.split(","):
        dtype = DTYPES[p]
        unet = UNet2DConditionModel(**UNET).to(device, dtype).eval()
        vae = AutoencoderKL(**VAE).to(device, dtype).eval()
        with torch.no_grad():
            for size in map(int, a.sizes.split(",")):
                lat = size // 8
                for b in map(int, a.batches.split(",")):
                    cases = []
                    if a.only != "vae":
                        x = torch.randn(b, 12, lat, lat, device=device, dtype=dtype)
                        t = torch.tensor(499, device=device)
                        ctx = torch.randn(b, 2, 1024, device=device, dtype=dtype)
                        cases.append(("unet", lambda: unet(x, t, encoder_hidden_states=ctx).sample))
                    if a.only != "unet":
                        z = torch.randn(b, 4, lat, lat, device=device, dtype=dtype)
                        cases.append(("vae_decode", lambda: vae.decode(z).sample))
                    for name, fn in cases:
                        s = timed(device, a.runs, fn)
                        row = dict(component=name, precision=p, size=size, batch=b, runs=len(s),
                                   median_seconds=statistics.median(s), all_seconds=s)
                        rows.append(row)
                        print(f"{name:<10} {p:<4} {size:>4} px (latent {lat}x{lat}) batch {b}: "
                              f"{row['median_seconds']:.3f} s (median of {len(s)})", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
