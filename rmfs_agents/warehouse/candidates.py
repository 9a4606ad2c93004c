"""The candidate pairs of a pruned decision epoch: each robot's k fitting tasks nearest by empty drive.

With ``max_candidates_per_robot = k`` the picking agent offers each free robot only the ``k`` open tasks
it can take (shelf free, Eq. 4 energy budget) with the shortest empty drive to the shelf; ties go to the
task created first (the lower column of the context). Small epochs apply the rule to dense robot x task
matrices (:func:`nearest_mask`). A large epoch on a map without walls, where the empty drive is the
Manhattan distance, finds the same pairs without any robot x task matrix (:func:`nearest_pairs`): a k-d
tree gives each robot a few more than ``k`` nearest shelves, and only a robot whose ``k``-th fitting
task lies as far as the farthest shelf returned (another shelf at that distance may have been left out)
or that has fewer than ``k`` fitting tasks among them is checked against every task.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["nearest_mask", "nearest_pairs"]


def _k_least(
    drive: np.ndarray, cols: np.ndarray, fits: np.ndarray, k: int, n_tasks: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per row of a block of pairs, the ``k`` fitting ones with the least ``(drive, column)``.

    Args:
        drive: Empty drive of each pair (whole cells), shape (R, W).
        cols: Task column of each pair (no column twice in a row), broadcastable to (R, W).
        fits: Whether the robot may take the pair, shape (R, W).
        k: Candidates per robot.
        n_tasks: Columns of the epoch (makes ``(drive, column)`` one number).

    Returns:
        Positions in the block, shape (R, min(k, W)), and which of them are kept (fitting pairs).
    """
    key = drive * float(n_tasks)  # drive, then column: exact in float64 for drives in whole cells
    key += cols
    key[~fits] = np.inf
    if key.shape[1] > k:
        idx = np.argpartition(key, k - 1, axis=1)[:, :k]
    else:
        idx = np.broadcast_to(np.arange(key.shape[1]), key.shape)
    return idx, np.isfinite(np.take_along_axis(key, idx, axis=1))


def nearest_mask(drive: np.ndarray, fits: np.ndarray, k: int) -> np.ndarray:
    """The rule on dense matrices: per row, the ``k`` fitting columns with the least ``(drive, column)``.

    Args:
        drive: Empty drive of every pair (whole cells), shape (R, T).
        fits: Pairs a robot may take, shape (R, T).
        k: Candidates per robot.

    Returns:
        The kept pairs, a boolean (R, T) mask (a subset of ``fits``).
    """
    n_t = drive.shape[1]
    idx, kept = _k_least(drive, np.arange(n_t), fits, k, n_t)
    mask = np.zeros_like(fits)
    mask[np.nonzero(kept)[0], idx[kept]] = True
    return mask


def nearest_pairs(
    robot_xy: np.ndarray,
    task_xy: np.ndarray,
    eligible: np.ndarray,
    k: int,
    fits: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rule without matrices, where drives are Manhattan distances: the pairs of :func:`nearest_mask`.

    Args:
        robot_xy: Grid cells (x, y) of the robots, shape (R, 2).
        task_xy: Grid cells (x, y) of the tasks' shelves, shape (T, 2).
        eligible: Columns a robot may take at all (shelf not busy), int, shape (E,).
        k: Candidates per robot.
        fits: ``fits(rows, cols, drive)``: whether robot ``rows[j]`` may take task ``cols[j]`` at empty
            drive ``drive[j]`` (the energy budget), a boolean array of the pairs.

    Returns:
        ``(rows, cols, drive)`` of the kept pairs, ordered by row, then column.
    """
    n_r, n_t = len(robot_xy), len(task_xy)
    empty = np.zeros(0, dtype=np.int64)
    if n_r == 0 or len(eligible) == 0:
        return empty, empty, empty
    n_query = min(len(eligible), 2 * k + 8)
    _, idx = cKDTree(task_xy[eligible]).query(robot_xy, k=n_query, p=1)
    cols = eligible[np.asarray(idx, dtype=np.int64).reshape(n_r, n_query)]
    drive = np.abs(robot_xy[:, None, :] - task_xy[cols]).sum(axis=2)
    rows = np.broadcast_to(np.arange(n_r)[:, None], cols.shape)
    ok = fits(rows.ravel(), cols.ravel(), drive.ravel()).reshape(n_r, n_query)
    # every shelf nearer than the farthest one returned was returned: the selection is exact where the
    # row's k-th fitting drive is below its farthest drive (or every eligible task was returned)
    kth = np.sort(np.where(ok, drive, np.iinfo(np.int64).max), axis=1)[:, min(k, n_query) - 1]
    exact = (n_query == len(eligible)) | ((ok.sum(axis=1) >= k) & (kth < drive.max(axis=1)))
    blocks = [(np.flatnonzero(exact), cols[exact], drive[exact], ok[exact])]
    check = np.flatnonzero(~exact)  # these robots are checked against every eligible task
    if len(check):
        d_all = np.abs(robot_xy[check][:, None, :] - task_xy[eligible][None, :, :]).sum(axis=2)
        c_all = np.broadcast_to(eligible, d_all.shape)
        r_all = np.broadcast_to(check[:, None], d_all.shape)
        ok_all = fits(r_all.ravel(), c_all.ravel(), d_all.ravel()).reshape(d_all.shape)
        blocks.append((check, c_all, d_all, ok_all))
    out = []
    for r, c, d, f in blocks:
        pos, kept = _k_least(d, c, f, k, n_t)
        rr = np.broadcast_to(r[:, None], pos.shape)[kept]
        out.append((rr, np.take_along_axis(c, pos, axis=1)[kept], np.take_along_axis(d, pos, axis=1)[kept]))
    rows_k, cols_k, drive_k = (np.concatenate(a) for a in zip(*out, strict=True))
    order = np.argsort(rows_k * n_t + cols_k)
    return rows_k[order], cols_k[order], drive_k[order]
