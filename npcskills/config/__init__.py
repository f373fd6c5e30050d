"""The training config: what it is (``schema``), what it accepts (``bounds``), how it is read
(``loading``) and the commented starter ``npcskills init`` writes (``starter``).

Below the run directory and the trainer in the layers (docs/architecture.md); imports no
torch.
"""
