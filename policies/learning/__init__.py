"""The learning policies of the paper: DQN and the improved DQN, with their building blocks.

Networks (:mod:`.networks`), replay buffers with priorities (:mod:`.replay`, Eq. 13-14), the utilitarian
selection (:mod:`.selection`, Eq. 10-12), the learner and policies (:mod:`.dqn`) and checkpoints
(:mod:`.checkpoint`). Everything here needs torch (the ``learn`` extra) but :mod:`.selection`.
"""
