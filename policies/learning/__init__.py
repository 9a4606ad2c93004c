"""The learning policies of the paper: DQN and the improved DQN, with their building blocks.

Networks (:mod:`.networks`), replay buffers with priorities (:mod:`.replay`, Eq. 13-14), the utilitarian
selection (:mod:`.selection`, Eq. 10-12), acting on the shared Q network (:mod:`.acting`), transitions
(:mod:`.transitions`), the learner (:mod:`.learner`), checkpoints and their checks (:mod:`.checkpoint`) and
the two registered policies (:mod:`.dqn`). Everything here needs torch (the ``learn`` extra) but
:mod:`.selection`.
"""
