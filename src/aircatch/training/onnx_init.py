"""Initialise a :class:`~aircatch.training.drone_net.DroneNet` from an exported ONNX model.

Only the ONNX file of an earlier detector may survive (the torch checkpoints are not shipped),
and the TorchScript exporter folds each batch norm into the convolution before it (eval mode):
the file holds, for every ``ConvBN``, one convolution with weight ``W`` and bias ``b``.  This
module maps each ONNX ``Conv`` node back to its module by the node name the exporter derives
from the module path (``/stages.1/stages.1.1/a/a.0/Conv`` -> ``stages.1.1.a.0``: each scope
repeats its parent's name when the parent is a container), and rebuilds
each batch norm so that the network computes exactly the folded function:

    BN(W x) = (W x - mu) / sqrt(var + eps) * gamma + beta = W x + b
    with gamma = sqrt(var + eps), beta = b + mu,

for any (mu, var).  Taking (mu, var) as the statistics of ``W x`` over a calibration batch makes
the train-mode batch norm (which normalises by the batch's own statistics, Ioffe and Szegedy
2015) start close to the folded function too, so fine-tuning starts from the exported model's
accuracy.  Modules absent from the file (a head added since) keep their fresh initialisation.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from aircatch.training.drone_net import DroneNet


def module_name(node_name: str) -> str:
    """Module path of a TorchScript-exported node: ``/lat32/lat32.0/Conv`` -> ``lat32.0``."""
    scopes = node_name.strip("/").split("/")[:-1]
    if not scopes:
        raise ValueError(f"ONNX node {node_name!r} has no module scope")
    full, prev = scopes[0], scopes[0]
    for seg in scopes[1:]:
        full += seg[len(prev):] if seg.startswith(prev + ".") else "." + seg
        prev = seg
    return full


def _folded_convs(path: Path) -> dict[str, tuple[torch.Tensor, torch.Tensor | None]]:
    """{module name: (weight, bias or None)} of every Conv node of an ONNX file."""
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(str(path)).graph
    inits = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in graph.initializer}
    for node in graph.node:
        # The exporter stores equal tensors once and names the copies through Identity nodes
        # (the fresh heads' biases are all the same prior).
        if node.op_type == "Identity" and node.input[0] in inits:
            inits[node.output[0]] = inits[node.input[0]]
    out = {}
    for node in graph.node:
        if node.op_type != "Conv":
            continue
        bias = inits[node.input[2]] if len(node.input) > 2 else None
        out[module_name(node.name)] = (inits[node.input[1]], bias)
    return out


@torch.no_grad()
def init_from_onnx(model: DroneNet, path: str | Path, calibration: torch.Tensor) -> list[str]:
    """Load the folded weights of ``path`` into ``model``; returns the names of the modules set.

    ``calibration`` is a (B, 3, S, S) batch of training inputs for the batch-norm statistics.

    Raises
    ------
    ValueError
        If a Conv of the file has no module of the same name and shape in ``model``.
    """
    modules = dict(model.named_modules())
    loaded: list[str] = []
    bns: dict[str, tuple[nn.BatchNorm2d, torch.Tensor]] = {}
    for name, (w, b) in _folded_convs(Path(path)).items():
        conv = modules.get(name)
        if not isinstance(conv, nn.Conv2d) or conv.weight.shape != w.shape:
            raise ValueError(f"ONNX conv {name} {tuple(w.shape)} has no match in the network")
        conv.weight.copy_(w)
        parent, _, idx = name.rpartition(".")
        bn = modules.get(f"{parent}.{int(idx) + 1}") if idx.isdigit() else None
        if isinstance(bn, nn.BatchNorm2d):
            # Identity batch norm plus the folded bias: exact in eval mode, for the statistics.
            bn.weight.fill_(1.0)
            bn.bias.copy_(b)
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
            bns[name] = (bn, b)
        else:
            conv.bias.copy_(b)
        loaded.append(name)
    stats: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def hook(name: str):
        def f(_mod, _inp, out):
            z = out.float()
            stats[name] = (z.mean(dim=(0, 2, 3)), z.var(dim=(0, 2, 3), unbiased=False))
        return f

    handles = [modules[n].register_forward_hook(hook(n)) for n in bns]
    was_training = model.training
    model.eval()
    model(calibration)
    model.train(was_training)
    for h in handles:
        h.remove()
    for name, (bn, b) in bns.items():
        mu, var = stats[name]
        bn.running_mean.copy_(mu)
        bn.running_var.copy_(var)
        bn.weight.copy_(torch.sqrt(var + bn.eps))
        bn.bias.copy_(b + mu)
    return loaded
