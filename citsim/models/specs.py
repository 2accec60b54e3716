"""The named models: CiT, the paper's ablation variants (Tables 4 and 5), PiP and CS-LSTM.

Variant 1: target history only (encoder-decoder). Variant 2: + neighbours
(current domain) and the fusion FCN. Variant 3: the ego plan (future domain)
and fusion, no neighbours. Variant 4: both domains fused by self-attention.
Variant 5: both domains with the Interaction Cross Domain module. CiT:
Variant 5 plus Intention Influence Evaluation. PiP: both domains' pooled
grids concatenated (no attention, no IIE, no intention channel) and fusion.
CS-LSTM: neighbours only, no plan, no fusion: the marginal baseline.
"""

from __future__ import annotations

from citsim.models.network import NetSpec

MODEL_SPECS: dict[str, NetSpec] = {
    "cit": NetSpec(),
    "cit_v1": NetSpec(use_current=False, use_future=False, interaction="none", use_iie=False, use_fusion=False),
    "cit_v2": NetSpec(use_future=False, interaction="none", use_iie=False),
    "cit_v3": NetSpec(use_current=False, interaction="none", use_iie=False),
    "cit_v4": NetSpec(interaction="self", use_iie=False),
    "cit_v5": NetSpec(use_iie=False),
    "pip": NetSpec(interaction="none", use_iie=False, intention_channel=False),
    "cslstm": NetSpec(use_future=False, interaction="none", use_iie=False, use_fusion=False, intention_channel=False),
}


def model_spec(name: str) -> NetSpec:
    if name not in MODEL_SPECS:
        raise ValueError(f"unknown model {name!r}; valid: {', '.join(MODEL_SPECS)}")
    return MODEL_SPECS[name]
