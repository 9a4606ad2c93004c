"""Experiments on top of the model.

Training (:mod:`.training`), policy comparisons (:mod:`.compare`), the paper's protocol and Figures 5-7
(:mod:`.figures`), and the local / Ray backends that run them (:mod:`.backends`).
"""
