"""Take a network away as a plain PyTorch artefact.

:func:`export_torchscript` writes a compiled genome as a TorchScript file. The file holds
the whole program (code, weights, index buffers), so ``torch.jit.load(path)`` runs it in a
process where torchagent is not installed. The loaded module keeps
:class:`~torchagent.nn.GenomeModule`'s interface: ``module(obs)`` is one time step with
the memory of Eq. 2 carried between calls, ``module.reset_state()`` starts an episode and
``module.detach_state()`` truncates backpropagation through time.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

import torch

from torchagent.genome import Genome
from torchagent.nn.module import GenomeModule, compile_genome

__all__ = ["GENOME_EXTRA_FILE", "export_torchscript"]

GENOME_EXTRA_FILE = "genome.json"
"""Name of the extra file in a TorchScript export that holds the genome file (JSON) of
the exported weights; read it with ``torch.jit.load(path, _extra_files=...)``."""


def export_torchscript(
    module_or_genome: GenomeModule | Genome,
    path: str | os.PathLike[str],
    *,
    dtype: torch.dtype = torch.float32,
) -> Path:
    """Write a network as a TorchScript file that loads with plain ``torch.jit.load``.

    The file is written atomically: to a temp file in the target's folder, then renamed
    over ``path``, so a failure never leaves a half-written file (an existing file at
    ``path`` stays as it was). Missing parent folders are created.

    The exported program starts an episode: it is scripted with its memory history
    cleared, whatever the state of ``module_or_genome`` (which is left untouched, so an
    episode in progress goes on). It stays on the module's device and dtype; pass
    ``map_location`` to ``torch.jit.load`` to load it elsewhere. The genome with the
    exported weights (:meth:`GenomeModule.to_genome`) is stored in the file as the extra
    file :data:`GENOME_EXTRA_FILE`.

    Args:
        module_or_genome: a compiled :class:`~torchagent.nn.GenomeModule`, or a genome,
            compiled here.
        path: the file to write.
        dtype: the floating dtype when a genome is given (ignored for a module, which
            keeps its own).

    Returns:
        The path written.

    Raises:
        TypeError: ``module_or_genome`` is neither a GenomeModule nor a Genome.
        IsADirectoryError: ``path`` is a directory (or ends with a path separator).
        ValueError: the genome is invalid, or the module's weights are not finite.
    """
    if isinstance(module_or_genome, Genome):
        module = compile_genome(module_or_genome, dtype=dtype)
    elif isinstance(module_or_genome, GenomeModule):
        module = module_or_genome
    else:
        raise TypeError(
            "export_torchscript needs a GenomeModule or a Genome, "
            f"got {type(module_or_genome).__name__}"
        )
    raw = os.fspath(path)
    target = Path(raw)
    if raw.endswith(("/", os.sep)) or target.is_dir():
        raise IsADirectoryError(f"export path {raw!r} is a directory; give a file name")
    genome_json = module.to_genome().to_json()
    with warnings.catch_warnings():
        # Recent torch releases deprecate TorchScript; its file format is still the one
        # plain torch.jit.load reads, which is what this function is for.
        warnings.filterwarnings("ignore", r".*torch\.jit\.(script|save)", DeprecationWarning)
        # Scripting makes a new module whose attributes can be rebound without touching
        # the original, so clearing its history leaves the caller's episode as it was.
        scripted = torch.jit.script(module)
        scripted.reset_state()
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                torch.jit.save(scripted, fh, _extra_files={GENOME_EXTRA_FILE: genome_json})
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return target
