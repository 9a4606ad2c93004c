"""Experiments on top of the model.

Training (:mod:`.training`, its run folder :mod:`.run_folder`), policy comparisons (:mod:`.compare`, with
:mod:`.compare_stats` and :mod:`.compare_plots`), the training sweep (:mod:`.sweep`), the paper's protocol
and Figures 5-7 (:mod:`.figures`), the local / Ray backends that run them (:mod:`.backends`), and the
progress every long command shows on stderr (:mod:`.progress`).
"""
