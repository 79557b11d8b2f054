"""``lgdkit export --format pt2``: the model compiled ahead of time by AOTInductor, one ``.pt2`` package.

The package (a PT2 archive, ``torch.export.pt2_archive``) holds two compiled programs and a manifest:

- ``text``: token ids ``int64 [1, L]`` (``2 <= L <= text_max_len``, a dynamic dimension) -> the prompt's token
  states ``float32 [1, L, Dt]`` (MiniLM, ``LGDCore.text_encoder``);
- ``query``: the letterboxed image ``uint8 [1, 3, S, S]``, the token states, their mask ``bool [1, L]`` and the
  noise seed ``int64 []`` -> grasps ``[K, 6]`` in model-input pixels, best first, and the patch attention
  ``[N]`` (``LGDCore.encode_image`` + ``sample`` + ``decode``).

K, the DDIM steps, the sampler (DDIM only), the image size S and the OpenMP thread count of the kernels are
fixed when the package is compiled (``export.json`` records them; :class:`Pt2Predictor` refuses other K or
steps in one line). The seed is a tensor input: the counter-based noise (``gaussian_noise``) is integer tensor
arithmetic, so ``predict(seed=...)`` draws the noise the TorchScript export and the eager model draw. What
``torch.export`` cannot take stays in Python, in :class:`Pt2Predictor`: the WordPiece tokenizer (over
strings; its vocabulary travels in the package as ``vocab.txt``), the letterbox and the mapping back to the
original pixels (the functions ``LGDCore`` uses: ``letterbox``, ``original_pixels``, ``attention_map``), so
one query program serves every image size. The same three, scripted, travel in the package too
(``frontend.ts.b64``, :class:`Frontend`) for the C++ runner (``export/lgd_runner.cpp``), which has no Python.
The weights are frozen into the compiled programs (Inductor's ``freezing``: prepacked convolutions and
matmuls, measured faster: docs/benchmarks.md §5).

Needs, at export time only, a C++ compiler (g++ or ``$CXX``) and a torch with ``torch.export`` and AOTInductor;
loading needs the same torch version (the package's kernels are compiled against it).
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Tuple

import numpy as np
import torch
from torch import Tensor, nn

from lgdkit import __version__, jsonio
from lgdkit.errors import InputError, ModelFileError, NotAvailableError
from lgdkit.model.letterbox import letterbox
from lgdkit.model.lgd import original_pixels

log = logging.getLogger(__name__)
FORMAT = "lgdkit-pt2/1"
"""``export.json``'s ``format`` of a package this module writes and reads."""
EXTRA_FILES = ("config.json", "export.json", "vocab.txt", "lgdkit_version.txt")
FRONTEND_FILE = "frontend.ts.b64"
"""The extra file holding :class:`Frontend` as a TorchScript file, base64 (a PT2 archive's extra files are text)."""
PT2_PRECISIONS = {"fp32": 1e-2, "bf16": 2.5}
"""Self-check tolerance (``grasp_set_distance`` of the package's grasps from its eager twin's, pixels) per
precision. int8 is not offered: its dynamic quantisation (``quantize_dynamic``) does not go through
``torch.export``. fp32: AOTInductor computed within 3.4e-4 px of the TorchScript export on the default model
(docs/benchmarks.md §5), the TorchScript export's bound holds. bf16: Inductor rounds bf16 in its own order (its
fused kernels keep fp32 intermediates the eager ops round to bf16), and ten sampler steps amplify that: 1.75 px
measured on the default model against its eager bf16 twin, where bf16 itself moves the grasps 10.9 px from fp32
(the TorchScript bf16 export's ``max_abs_diff_vs_fp32``), hence 2.5 px and not the TorchScript export's 1.0."""


class TextProgram(nn.Module):
    """What the ``text`` program computes: token ids [1, L] -> token states [1, L, Dt] (every id a real token,
    as ``LGDCore.encode_prompt`` encodes one prompt)."""

    def __init__(self, text_encoder: nn.Module):
        super().__init__()
        self.text_encoder = text_encoder

    def forward(self, ids: Tensor) -> Tensor:
        tokens, _ = self.text_encoder(ids, torch.ones_like(ids, dtype=torch.bool))
        return tokens


class QueryProgram(nn.Module):
    """What the ``query`` program computes: ``LGDCore.infer_tokens`` after the letterbox and before the mapping
    back to the original pixels, with the sampler settings fixed and the seed a tensor."""

    def __init__(self, core: nn.Module, steps: int, samples: int):
        super().__init__()
        self.core = core
        self.steps = steps
        self.samples = samples

    def forward(self, image: Tensor, tokens: Tensor, mask: Tensor, seed: Tensor) -> tuple[Tensor, Tensor]:
        """image uint8 [1, 3, S, S], tokens [1, L, Dt], mask bool [1, L], seed int64 [] -> grasps [K, 6]
        (model-input pixels, best first), attention [N]."""
        patches = self.core.encode_image(image)
        x0, scores, attn = self.core.sample(patches, tokens, mask, seed, self.steps, self.samples, False)
        return self.core.decode(x0[0], scores[0]), attn[0]


class Frontend(nn.Module):
    """What runs around the two compiled programs, scripted for a runner without Python (the C++ runner):
    ``tokenize`` (the WordPiece tokenizer), ``prepare`` (the letterbox) and ``finish`` (the mapping back to the
    original pixels), the very functions :class:`Pt2Predictor` calls, plus the package's settings."""

    def __init__(self, tokenizer: nn.Module, image_size: int, has_text: bool, threads: int):
        super().__init__()
        self.tokenizer = tokenizer
        self.S = int(image_size)
        self.has_text = bool(has_text)
        self.compiled_threads = int(threads)

    def forward(self, prompt: str) -> Tensor:
        return self.tokenize(prompt)

    @torch.jit.export
    def tokenize(self, prompt: str) -> Tensor:
        """A prompt -> the text program's token ids int64 [1, L]."""
        return self.tokenizer(prompt).unsqueeze(0)

    @torch.jit.export
    def text_program(self) -> bool:
        """Whether the package has a text program (else the query takes ``no_text_tokens``)."""
        return self.has_text

    @torch.jit.export
    def threads(self) -> int:
        """The OpenMP thread count compiled into the kernels."""
        return self.compiled_threads

    @torch.jit.export
    def no_text_tokens(self) -> Tuple[Tensor, Tensor]:
        """A no-text model's one constant token and its mask (as :class:`Pt2Predictor`)."""
        return torch.zeros(1, 1, 1), torch.ones(1, 1, dtype=torch.bool)

    @torch.jit.export
    def prepare(self, image: Tensor) -> Tuple[Tensor, Tensor]:
        """uint8 [H, W, 3] -> the letterboxed query input uint8 [1, 3, S, S], and (scale, pad_x, pad_y)."""
        lb, scale, pad_x, pad_y = letterbox(image, self.S)
        return lb, torch.tensor([scale, pad_x, pad_y], dtype=torch.float64)

    @torch.jit.export
    def finish(self, grasps: Tensor, fit: Tensor, height: int, width: int) -> Tensor:
        """The query's grasps [K, 6] in model-input pixels -> float32 [K, 6] in the original image's."""
        return original_pixels(grasps.float(), float(fit[0]), float(fit[1]), float(fit[2]), height, width)


def frontend_b64(tokenizer: nn.Module | None, image_size: int, threads: int) -> str:
    """:class:`Frontend` scripted and saved, base64 (``FRONTEND_FILE``). A no-text model gets a tokenizer of
    the four special tokens (``tokenize`` is then never called)."""
    import base64
    import io

    from lgdkit.model.text import WordPieceTokenizer

    has_text = tokenizer is not None
    if tokenizer is None:
        tokenizer = WordPieceTokenizer(["[PAD]", "[UNK]", "[CLS]", "[SEP]"], max_len=2)
    buf = io.BytesIO()
    torch.jit.save(torch.jit.script(Frontend(tokenizer, image_size, has_text, threads).eval()), buf)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _archive_api():
    """(package_pt2, load_pt2) of this torch's PT2 archive, or NotAvailableError."""
    try:
        from torch.export.pt2_archive._package import load_pt2, package_pt2
    except ImportError:
        raise NotAvailableError(f"this torch ({torch.__version__}) cannot read or write AOTInductor packages "
                                "(no torch.export.pt2_archive): use torch 2.8 or later, or the TorchScript "
                                "export (--format ts).") from None
    return package_pt2, load_pt2


def _cxx_candidates() -> list:
    """The C++ compilers Inductor would try: its ``cpp.cxx`` setting when it is loaded, else its default ($CXX,
    else g++), so that this check does not import Inductor (seconds) before it is needed."""
    import sys

    config = sys.modules.get("torch._inductor.config")
    if config is not None:
        cxx = config.cpp.cxx
        return [c for c in (cxx if isinstance(cxx, list | tuple) else (cxx,)) if c]
    return [os.environ.get("CXX") or "g++"]


def check_toolchain() -> None:
    """NotAvailableError (one sentence) unless this machine can compile a pt2 export: a C++ compiler where
    Inductor looks for one, torch.export, AOTInductor (``torch._inductor.aot_compile``) and the PT2 archive."""
    import shutil

    candidates = _cxx_candidates()
    if not any(shutil.which(c) for c in candidates):
        raise NotAvailableError(f"no C++ compiler found ({', '.join(candidates) or 'none configured'}; set $CXX to "
                                "another): AOTInductor compiles the model to C++ at export time; install g++, or "
                                "use --format ts.")
    import importlib

    try:
        importlib.import_module("torch.export")
        importlib.import_module("torch._inductor").aot_compile  # noqa: B018 (absent in a torch without AOTInductor)
    except (ImportError, AttributeError):
        raise NotAvailableError(f"this torch ({torch.__version__}) has no AOTInductor (torch.export and "
                                "torch._inductor.aot_compile): use torch 2.8 or later, or --format ts.") from None
    _archive_api()


def check_pt2_out_path(out) -> Path:
    """The package path, checked before any work: a ``.pt2`` file name, not a folder, under a folder."""
    out = Path(out)
    if out.is_dir():
        raise InputError(f"--out {out} is a folder; give the package's file name, e.g. {out / 'lgd.pt2'}.")
    if out.suffix != ".pt2":
        raise InputError(f"--out {out}: a --format pt2 export is an AOTInductor package ending in .pt2.")
    parent = next((p for p in [out.parent, *out.parent.parents] if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise InputError(f"--out {out}: {parent} is a file, not a folder.")
    return out


def export_pt2(model="default", out: str | os.PathLike = "export/lgd.pt2", steps: int | None = None,
               samples: int | None = None, sampler: str = "ddim", tolerance_px: float | None = None,
               text_weights: str | None = None, check_prompt: str = "grasp the red block",
               precision: str = "fp32", threads: int | None = None, freezing: bool = True) -> dict:
    """torch.export the two programs of a model, compile them with AOTInductor into one ``.pt2`` package
    (atomically), reload it and check it against the eager model; -> a report like ``export_model``'s.

    ``precision``: fp32 | bf16 (``lgdkit.export.with_precision``, the TorchScript export's build: batch norms
    folded, channels-last backbone, fused fp32 sampler or bf16 Linear layers and convolutions). ``threads``:
    the OpenMP thread count compiled into the kernels (default: torch's). The check runs the reloaded package's
    ``predict`` on ``sample_image`` with seeds 0 and 1 against the eager model at the same precision: the
    largest ``grasp_set_distance`` must be at most ``tolerance_px`` (default ``PT2_PRECISIONS[precision]``),
    else ModelFileError. The report's ``max_abs_diff_vs_fp32`` is the distance from the fp32 eager model."""
    from lgdkit.export import (
        _TermAsInterrupt,
        _tmp_prefix,
        _umask,
        grasp_set_distance,
        load_for_export,
        sample_image,
        sweep_stale_tmp,
        with_precision,
    )

    if precision not in PT2_PRECISIONS:
        raise InputError(f"--format pt2 takes --precision {' or '.join(PT2_PRECISIONS)}, not {precision!r} (int8's "
                         "dynamic quantisation does not go through torch.export; use --format ts).")
    if sampler != "ddim":
        raise InputError(f"--format pt2 runs the DDIM sampler only, not {sampler!r} (DDPM's T-step loop would be "
                         "unrolled into the compiled program; use --format ts).")
    tolerance_px = PT2_PRECISIONS[precision] if tolerance_px is None else tolerance_px
    if not (isinstance(tolerance_px, int | float) and 0 <= tolerance_px < float("inf")):
        raise InputError(f"--tolerance must be a finite number >= 0, not {tolerance_px!r}.")
    threads = torch.get_num_threads() if threads is None else int(threads)
    if threads < 1:
        raise InputError(f"--threads must be at least 1, not {threads}.")
    out = check_pt2_out_path(out)
    check_toolchain()
    package_pt2, _ = _archive_api()
    model, name, samples, steps, sampler = load_for_export(model, text_weights, samples, steps, sampler)
    cfg = model.cfg
    t0 = time.perf_counter()
    twin = with_precision(model.core, precision)
    has_text = cfg.text != "none"
    image = torch.from_numpy(sample_image(max(64, cfg.image_size)))
    with torch.no_grad():
        lb = twin.letterbox(image)[0]
        tokens, mask = twin.encode_prompt(check_prompt)
    inductor = {"freezing": bool(freezing), "cpp.threads": threads}
    files, compile_s = {}, {}
    old_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        if has_text:
            ids = twin.tokenizer(check_prompt).unsqueeze(0)
            L = torch.export.Dim("L", min=2, max=int(cfg.text_max_len))
            files["text"], compile_s["text"] = _compile(TextProgram(twin.text_encoder).eval(), (ids,),
                                                       ({1: L},), inductor)
            dyn = ({}, {1: L}, {1: L}, {})
        else:
            dyn = None
        args = (lb, tokens, mask, torch.tensor(0, dtype=torch.int64))
        files["query"], compile_s["query"] = _compile(QueryProgram(twin, steps, samples).eval(), args, dyn,
                                                      inductor)
    finally:
        torch.set_num_threads(old_threads)
    tok = twin.tokenizer
    vocab = sorted(tok.vocab, key=tok.vocab.get) if has_text else []
    export = {"format": FORMAT, "programs": sorted(files), "steps": steps, "samples": samples, "sampler": sampler,
              "model": name, "image_size": cfg.image_size, "grid": int(twin.head.grid), "precision": precision,
              "threads": threads, "freezing": bool(freezing), "text_max_len": int(cfg.text_max_len),
              "lowercase": bool(getattr(tok, "lowercase", True)), "torch_version": torch.__version__}
    extra = {"config.json": json.dumps(cfg.to_dict(), sort_keys=True), "export.json": json.dumps(export),
             "vocab.txt": "\n".join(vocab), "lgdkit_version.txt": __version__,
             FRONTEND_FILE: frontend_b64(tok if has_text else None, cfg.image_size, threads)}
    out.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_tmp(out)
    with _TermAsInterrupt():
        # ".tmp" for sweep_stale_tmp, ".pt2" for torch's loader (it warns about any other name)
        fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(out), suffix=".tmp.pt2", dir=out.parent)
        os.close(fd)
        try:
            with open(tmp, "w+b") as f:
                package_pt2(f, aoti_files=files, extra_files=extra)
            export_s = time.perf_counter() - t0
            worst = worst_fp32 = 0.0
            reloaded = Pt2Predictor(tmp)
            img = image.numpy()
            for seed in (0, 1):
                got = reloaded.predict(img, check_prompt, seed=seed).grasps
                with torch.no_grad():
                    want = twin.infer(image, check_prompt, seed, steps, samples, False)[0].float().numpy()
                fp32 = model.predict(img, check_prompt, samples=samples, steps=steps, seed=seed).grasps
                worst = max(worst, grasp_set_distance(got, want))
                worst_fp32 = max(worst_fp32, grasp_set_distance(got, fp32))
            if not worst <= tolerance_px:
                raise ModelFileError(f"export check failed: the pt2 package differs from the eager model by "
                                     f"{worst:.3g} px (tolerance {tolerance_px}).")
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, out)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return {"artifact": str(out), "format": "pt2", "artifact_mb": round(out.stat().st_size / 2**20, 1),
            "max_abs_diff": worst, "tolerance": tolerance_px, "precision": precision,
            "max_abs_diff_vs_fp32": worst_fp32, "steps": steps, "samples": samples, "sampler": sampler,
            "model": name, "threads": threads, "freezing": bool(freezing),
            "compile_s": {k: round(v, 1) for k, v in compile_s.items()}, "export_s": round(export_s, 1),
            "lgdkit_version": __version__}


def _compile(program: nn.Module, args: tuple, dynamic_shapes, inductor: dict) -> tuple[list, float]:
    """torch.export ``program`` on ``args`` and compile it with AOTInductor -> (its generated files, seconds)."""
    t0 = time.perf_counter()
    with torch.no_grad():
        ep = torch.export.export(program, args, dynamic_shapes=dynamic_shapes)
        gm = ep.module(check_guards=False) if "check_guards" in _params(ep.module) else ep.module()
        files = torch._inductor.aot_compile(gm, args, options={**inductor, "aot_inductor.package": True})
    return files, time.perf_counter() - t0


def _params(fn) -> tuple:
    import inspect

    try:
        return tuple(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        return ()


def read_manifest(path) -> dict:
    """The manifest of an lgdkit pt2 package, read from the archive without loading its programs:
    {"config", "export", "vocab", "lgdkit_version"}. ModelFileError (one sentence) for a missing file, a file
    that is no zip archive, a PT2 package that is not an lgdkit export, or a manifest that does not fit."""
    from lgdkit.model.config import LGDConfig, check_sampling

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path} not found: pass the .pt2 file written by `lgdkit export --format pt2`.")
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            files = {}
            for key in EXTRA_FILES:
                hit = next((n for n in names if n.endswith(f"/extra/{key}")), None)
                files[key] = zf.read(hit).decode("utf-8", "replace") if hit else None
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as err:
        raise ModelFileError(f"{path} is not a PT2 package ({err.__class__.__name__}): a corrupt or foreign "
                             "file.") from None
    if not files["lgdkit_version.txt"] or not files["config.json"] or not files["export.json"]:
        raise ModelFileError(f"{path} is a zip archive but not an lgdkit pt2 export (no embedded lgdkit "
                             "manifest); make one with `lgdkit export --format pt2`.")
    where = f"the config.json inside {path}"
    cfg = LGDConfig.from_dict(jsonio.loads(files["config.json"], where, ModelFileError), where=where)
    export = jsonio.loads(files["export.json"], f"the export.json inside {path}", ModelFileError)
    if not isinstance(export, dict) or export.get("format") != FORMAT:
        raise ModelFileError(f"the export.json inside {path} is not of format {FORMAT} (re-export it with this "
                             f"lgdkit's `lgdkit export --format pt2`).")
    try:
        check_sampling(cfg, export.get("samples"), export.get("steps"), export.get("sampler"))
    except InputError as err:
        raise ModelFileError(f"the export.json inside {path}: {err}") from None
    programs = export.get("programs")
    need = ["query", "text"] if cfg.text != "none" else ["query"]
    if not isinstance(programs, list) or sorted(programs) != need:
        raise ModelFileError(f"the export.json inside {path} lists programs {programs!r}, expected {need}.")
    missing = [p for p in programs if not any(f"/data/aotinductor/{p}/" in n for n in names)]
    if missing:
        raise ModelFileError(f"{path} lacks the compiled program(s) {', '.join(missing)}: a truncated or edited "
                             "package.")
    vocab = (files["vocab.txt"] or "").split("\n")
    if cfg.text != "none" and len(vocab) < 4:
        raise ModelFileError(f"{path} has no tokenizer vocabulary (vocab.txt): re-export it.")
    return {"config": cfg.to_dict(), "export": export, "vocab": vocab, "lgdkit_version": files["lgdkit_version.txt"]}


class Pt2Predictor:
    """``predict(image, prompt, ...)`` over an lgdkit pt2 package, the contract of the TorchScript export's
    ``lgdkit.export.ExportedPredictor``: the tokenizer, the letterbox and the mapping to the original pixels in
    Python, the prompt's token states cached per prompt string (``prompt_cache``: a repeated prompt skips the
    text program), the query program for the rest."""

    def __init__(self, path):
        import dataclasses

        from lgdkit.model.config import LGDConfig, check_sampling
        from lgdkit.model.lgd import PromptCache

        path = Path(path)
        self.meta = read_manifest(path)
        self.model_dir = str(path)
        export = self.meta["export"]
        cfg = LGDConfig.from_dict(self.meta["config"], where=f"the config.json inside {path}")
        self._samples, steps, self.sampler = check_sampling(cfg, export["samples"], export["steps"],
                                                            export["sampler"])
        self.cfg = dataclasses.replace(cfg, samples=self._samples, steps=steps, sampler=self.sampler)
        self.S, self.grid = int(export["image_size"]), int(export["grid"])
        self.precision = str(export["precision"])
        if export.get("threads") is not None and int(export["threads"]) != torch.get_num_threads():
            log.warning("%s was compiled for %d threads; this process runs %d (torch.get_num_threads()): its "
                        "kernels use the compiled count, so re-export it with --threads %d for this machine",
                        path, int(export["threads"]), torch.get_num_threads(), torch.get_num_threads())
        if export.get("torch_version") != torch.__version__:
            log.warning("%s was compiled with torch %s; this is torch %s: AOTInductor packages are tied to the "
                        "torch version that compiled them (re-export it if it fails)", path,
                        export.get("torch_version"), torch.__version__)
        _, load_pt2 = _archive_api()
        try:
            runners = load_pt2(str(path)).aoti_runners
        except Exception as err:  # torch raises RuntimeError variants for a package it cannot load
            first = (str(err).strip().splitlines() or [""])[0][:160]
            raise ModelFileError(f"{path}: its compiled programs do not load ({err.__class__.__name__}: "
                                 f"{first}).") from None
        self.query = runners.get("query")
        self.text = runners.get("text")
        if self.query is None or (cfg.text != "none" and self.text is None):
            raise ModelFileError(f"{path} lacks the compiled programs it lists ({', '.join(export['programs'])}).")
        self.tokenizer = None
        if cfg.text != "none":
            from lgdkit.model.text import WordPieceTokenizer

            self.tokenizer = WordPieceTokenizer(self.meta["vocab"], max_len=int(export["text_max_len"]),
                                                lowercase=bool(export.get("lowercase", True)))
        self.prompt_cache = PromptCache()

    def check_settings(self, samples=None, steps=None, sampler=None) -> None:
        """InputError (one sentence) for sampler settings other than the ones compiled into the package."""
        asked = {"--samples": (samples, self._samples), "--steps": (steps, self.cfg.steps),
                 "--sampler": (sampler, self.sampler)}
        for flag, (want, baked) in asked.items():
            if want is not None and want != baked:
                hint = ("a pt2 export runs DDIM only: use a TorchScript export (--format ts) for it" if
                        flag == "--sampler" else f"re-export it with `lgdkit export --format pt2 {flag} {want}`")
                raise InputError(f"{self.model_dir} was exported with {flag} {baked}; {hint}, or leave {flag} out.")

    def _encode(self, prompt: str) -> tuple[Tensor, Tensor]:
        if self.tokenizer is None:  # no-text model: one constant token
            return torch.zeros(1, 1, 1), torch.ones(1, 1, dtype=torch.bool)
        from lgdkit.model.lgd import check_prompt_window

        check_prompt_window(self.tokenizer, prompt)
        ids = self.tokenizer(prompt).unsqueeze(0)
        with torch.no_grad():
            tokens = self.text(ids)
        tokens = tokens[0] if isinstance(tokens, list | tuple) else tokens
        return tokens, torch.ones(ids.shape, dtype=torch.bool)

    def encode_prompt(self, prompt: str) -> tuple[Tensor, Tensor]:
        """The prompt's (token states [1, L, Dt], mask [1, L]) by the text program, kept in ``prompt_cache``."""
        return self.prompt_cache.get(prompt, self._encode)

    def predict(self, image, prompt: str, samples=None, steps=None, seed=0, top_k=None, sampler=None,
                prompt_cache=None):
        """image uint8 [H, W, 3] RGB, any size -> Prediction: grasps [K, 6] in the original pixels, best
        first, and the attention map [H, W]. ``seed`` None is 0 (as for the TorchScript export)."""
        from lgdkit.model.letterbox import letterbox
        from lgdkit.model.lgd import Prediction, attention_map, check_outputs, original_pixels

        self.check_settings(samples, steps, sampler)
        t0 = time.perf_counter()
        img = torch.as_tensor(np.ascontiguousarray(image))
        if img.dim() != 3 or img.shape[2] != 3 or img.dtype != torch.uint8:
            raise InputError(f"{self.model_dir} takes a uint8 RGB image [H, W, 3], not {img.dtype} "
                             f"{list(img.shape)}.")
        H, W = int(img.shape[0]), int(img.shape[1])
        tokens, mask = prompt_cache if isinstance(prompt_cache, tuple) else self.encode_prompt(prompt)
        t1 = time.perf_counter()
        with torch.no_grad():
            lb, scale, pad_x, pad_y = letterbox(img, self.S)
            out = self.query(lb, tokens, mask, torch.tensor(0 if seed is None else int(seed), dtype=torch.int64))
            grasps = original_pixels(out[0].float(), scale, pad_x, pad_y, H, W)
            attn = attention_map(out[1].float(), self.grid, self.S, H, W)
        g, a = check_outputs(grasps, attn, self._samples, (H, W), self.model_dir)
        if top_k is not None:
            g = g[:top_k]
        t2 = time.perf_counter()
        return Prediction(g, a, {"text": (t1 - t0) * 1e3, "image_and_sampling": (t2 - t1) * 1e3,
                                 "total": (t2 - t0) * 1e3})
