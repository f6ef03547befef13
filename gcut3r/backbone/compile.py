"""The compiled fast path: ``torch.compile`` of the repeated regions of a CUT3R / G-CUT3R model.

Compiling the transformer blocks one by one ("regional" compilation) instead of the whole
recurrent forward keeps the Python control flow (views, state, priors present or not) in eager
mode and gives each block type one compiled graph that every instance reuses, so the cold start
is one compilation per block type and shape class, not per layer. What is compiled: every encoder
block (``Block``: the image and ray-map encoders, the prior encoders of G-CUT3R), every decoder
block (``DecoderBlock``: both decoders, the pose memory) and every head block
(``ConditionModulationBlock``). ``nn.Module.compile`` compiles in place: parameter names,
checkpoints and ``state_dict`` are unchanged.

Numerics: Inductor is asked to round where eager mode rounds (``emulate_precision_casts``): the
image encoder rounds q and k to float16 around RoPE as the official kernels do, and a fused kernel
that skipped that rounding would move the outputs by ~1e-4; with it the compiled model stays
within 1e-4 of eager mode (``tests/backbone/test_compile.py``).

Variants: one block type takes several forms — decoder blocks with and without RoPE (the pose
memory has none), with and without injected guidance, as image or as state decoder, at several
token counts — each a graph of its own. Dynamo's default of 8 graphs per function would send the
rest back to eager mode without an error, so compiling raises that limit to
:data:`RECOMPILE_LIMIT` (never lowers it).

Shapes: the first call with a new token count N (or batch) recompiles once; the second such call
marks the dimension dynamic (PyTorch's automatic dynamic shapes), so training over several
resolutions settles after a few batches. ``dynamic=True`` starts dynamic, ``False`` compiles one
graph per shape (each resolution bucket its own).
"""

from __future__ import annotations

from typing import Literal

from torch import nn

from gcut3r.errors import ConfigError
from gcut3r.layers.block import Block
from gcut3r.layers.decoder_block import DecoderBlock
from gcut3r.layers.modulation import ConditionModulationBlock

#: The block types that are compiled (their instances repeat through the model).
COMPILED_BLOCKS: tuple[type[nn.Module], ...] = (Block, DecoderBlock, ConditionModulationBlock)
CompileMode = Literal["default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs"]
MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
#: Graphs per compiled function before Dynamo falls back to eager mode (its default is 8).
RECOMPILE_LIMIT = 64


def compile_blocks(model: nn.Module, mode: str = "default", dynamic: bool | None = None) -> list[str]:
    """Compile every repeated block of ``model`` in place; returns the compiled modules' names.

    Args:
        model: A CUT3R or G-CUT3R (or any module holding the block types of ``COMPILED_BLOCKS``).
        mode: ``torch.compile``'s mode.
        dynamic: ``torch.compile``'s ``dynamic``: None = automatic (recompile once, then dynamic).
    """
    if mode not in MODES:
        raise ConfigError(f"compile mode must be one of {', '.join(MODES)}, got {mode!r}")
    import torch._dynamo
    from torch._inductor import list_mode_options

    torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, RECOMPILE_LIMIT)
    options = {**list_mode_options(mode, dynamic), "emulate_precision_casts": True}
    names = []
    for name, module in model.named_modules():
        if isinstance(module, COMPILED_BLOCKS) and not getattr(module, "_gcut3r_compiled", False):
            module.compile(options=options, dynamic=dynamic)
            module._gcut3r_compiled = True
            names.append(name)
    return names


def is_compiled(model: nn.Module) -> bool:
    """Whether :func:`compile_blocks` compiled ``model``'s blocks."""
    return any(getattr(m, "_gcut3r_compiled", False) for m in model.modules())
