/*
 * The compiled core of the motion layer: one tick of lifelong PIBT (Okumura et al., AIJ 2022), the same
 * algorithm, order of choices and tie-breaks as TrafficPlanner.step in traffic.py, line for line.
 *
 * traffic.py is the reference and the fallback; traffic_native.py builds this file with the system's C
 * compiler, loads it with ctypes and keeps the planner's state in numpy arrays that both sides share.
 * tests/test_traffic_native.py runs both planners side by side and requires every tick to be identical.
 *
 * Cells and robots are int64 indices, NOBODY = -1. A robot's distance field is an int32 array (its
 * address in field[i]) or 0 where the Manhattan metric is exact (goal at (gx[i], gy[i])).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define NOBODY (-1)
#define MAX_PUSH_DEPTH 256
#define INF_DIST 1073741823 /* np.iinfo(np.int32).max // 2, rmfs_agents.warehouse.distance_fields.INF */

typedef struct {
    int64_t n, ncells, tick;
    int64_t *pos, *goal, *next, *occupant, *reserved, *entry, *gx, *gy;
    uint8_t *busy, *loaded, *parking;
    double *priority, *urgent;
    int64_t *field; /* addresses of int32 fields, 0: Manhattan */
    int64_t *cx, *cy, *qnext;
    int64_t *nbr_start, *nbr; /* neighbours (CSR) */
    int64_t *mu_start, *mu;   /* moves unloaded */
    int64_t *ml_start, *ml;   /* moves loaded, in lane direction */
    int64_t *pl_start, *pl;   /* a loaded robot pushed: both ways */
    /* work space, n each */
    int64_t *seeking, *order_tmp, *moved_flag;
} Planner;

static int has(const int64_t *a, int64_t len, int64_t v) {
    for (int64_t j = 0; j < len; j++)
        if (a[j] == v) return 1;
    return 0;
}

/* _candidates: cells robot i may take next from c (itself included), closest to its goal first. */
static int candidates(const Planner *P, int64_t i, int64_t c, int pushed, int64_t *out) {
    int64_t q = P->qnext[c];
    if (q >= 0) {
        out[0] = q;
        out[1] = c;
        return 2;
    }
    const int64_t *start, *list;
    if (P->loaded[i]) {
        start = pushed ? P->pl_start : P->ml_start;
        list = pushed ? P->pl : P->ml;
    } else {
        start = P->mu_start;
        list = P->mu;
    }
    int64_t opts[8];
    int64_t no = start[c + 1] - start[c];
    memcpy(opts, list + start[c], (size_t)no * sizeof(int64_t));
    int64_t e = P->entry[i];
    if (has(P->nbr + P->nbr_start[c], P->nbr_start[c + 1] - P->nbr_start[c], e) && e != c && !has(opts, no, e))
        opts[no++] = e;
    int64_t salt = (i * 40503 + P->tick * 9973) & 7;
    int64_t big = P->ncells;
    int64_t keys[8];
    int nk = 0;
    const int32_t *f = (const int32_t *)(intptr_t)P->field[i];
    if (f == NULL) {
        int64_t gx = P->gx[i], gy = P->gy[i];
        for (int64_t j = 0; j < no; j++) {
            int64_t n = opts[j];
            int64_t d = llabs(P->cx[n] - gx) + llabs(P->cy[n] - gy);
            keys[nk++] = (d * 8 + ((n + salt) & 7)) * big + n;
        }
        int64_t d = llabs(P->cx[c] - gx) + llabs(P->cy[c] - gy);
        keys[nk++] = (d * 8 + ((c + salt) & 7)) * big + c;
    } else {
        for (int64_t j = 0; j < no; j++) {
            int64_t n = opts[j];
            if (f[n] < INF_DIST) keys[nk++] = ((int64_t)f[n] * 8 + ((n + salt) & 7)) * big + n;
        }
        int64_t fc = f[c] < INF_DIST ? f[c] : INF_DIST;
        keys[nk++] = (fc * 8 + ((c + salt) & 7)) * big + c;
    }
    for (int a = 1; a < nk; a++) { /* keys are distinct (the cell is in the key): any sort is the sort */
        int64_t k = keys[a];
        int b = a - 1;
        while (b >= 0 && keys[b] > k) {
            keys[b + 1] = keys[b];
            b--;
        }
        keys[b + 1] = k;
    }
    for (int a = 0; a < nk; a++) out[a] = keys[a] % big;
    return nk;
}

/* _cornered: whether robot k can leave its cell only into cell c. */
static int cornered(const Planner *P, int64_t k, int64_t c) {
    int64_t pk = P->pos[k];
    int64_t q = P->qnext[pk];
    if (q >= 0) return q == c;
    const int64_t *start = P->loaded[k] ? P->pl_start : P->mu_start;
    const int64_t *list = P->loaded[k] ? P->pl : P->mu;
    for (int64_t j = start[pk]; j < start[pk + 1]; j++)
        if (list[j] != c) return 0;
    return 1;
}

/* _head_on: whether robot k (in i's best cell, with work to do) wants i's cell c next. */
static int head_on(const Planner *P, int64_t k, int64_t c, int pushed) {
    if (pushed || P->parking[k] || P->pos[k] == P->goal[k]) return 0;
    int64_t cands[8];
    candidates(P, k, P->pos[k], 0, cands);
    return cands[0] == c;
}

/* _choices: robot i's cells in order of preference after PIBT's two refinements. */
static int choices(const Planner *P, int64_t i, int64_t c, int pushed, int64_t *out, int64_t *follower,
                   int64_t *v0) {
    int64_t cands[8];
    int nc = candidates(P, i, c, pushed, cands);
    *v0 = cands[0];
    *follower = NOBODY;
    int64_t k = P->occupant[*v0];
    if (k == NOBODY || k == i || P->next[k] != NOBODY || *v0 == c) {
        memcpy(out, cands, (size_t)nc * sizeof(int64_t));
        return nc;
    }
    int no = 0;
    if (cornered(P, k, c)) {
        for (int a = 1; a < nc; a++)
            if (cands[a] != c) out[no++] = cands[a];
        out[no++] = c;
        return no;
    }
    if (head_on(P, k, c, pushed)) {
        for (int a = 1; a < nc; a++)
            if (cands[a] != c) out[no++] = cands[a];
        out[no++] = *v0;
        out[no++] = c;
        *follower = k;
        return no;
    }
    memcpy(out, cands, (size_t)nc * sizeof(int64_t));
    return nc;
}

/* _pibt: PIBT(i), Alg. 1: give robot i a cell for the next tick; 0 if it must stay (pushed, no room). */
static int pibt(Planner *P, int64_t i, int pushed, int depth) {
    int64_t *nxt = P->next, *res = P->reserved, *occ = P->occupant;
    int64_t c = P->pos[i];
    if (depth > MAX_PUSH_DEPTH) {
        nxt[i] = c;
        res[c] = i;
        return 0;
    }
    int64_t cands[8], follower, v0;
    int nc = choices(P, i, c, pushed, cands, &follower, &v0);
    for (int a = 0; a < nc; a++) {
        int64_t v = cands[a];
        if (res[v] != NOBODY) continue;
        int64_t k = occ[v];
        if (k != NOBODY && k != i && nxt[k] == c) continue; /* no swaps */
        nxt[i] = v;
        res[v] = i;
        if (k != NOBODY && k != i && nxt[k] == NOBODY && !pibt(P, k, 1, depth + 1)) continue;
        if (follower != NOBODY && v != v0 && v != c && nxt[follower] == NOBODY && res[c] == NOBODY) {
            nxt[follower] = c;
            res[c] = follower;
        }
        return 1;
    }
    nxt[i] = c;
    res[c] = i;
    return 0;
}

/* Stable sort of idx[0..m) by key descending (Python's sort(key=..., reverse=True)). */
static void sort_desc(int64_t *idx, int64_t *tmp, const double *key, int64_t m) {
    if (m < 2) return;
    if (m <= 16) {
        for (int64_t a = 1; a < m; a++) {
            int64_t x = idx[a];
            double kx = key[x];
            int64_t b = a - 1;
            while (b >= 0 && key[idx[b]] < kx) {
                idx[b + 1] = idx[b];
                b--;
            }
            idx[b + 1] = x;
        }
        return;
    }
    int64_t h = m / 2;
    sort_desc(idx, tmp, key, h);
    sort_desc(idx + h, tmp, key, m - h);
    int64_t a = 0, b = h, o = 0;
    while (a < h && b < m) tmp[o++] = (key[idx[b]] > key[idx[a]]) ? idx[b++] : idx[a++];
    while (a < h) tmp[o++] = idx[a++];
    while (b < m) tmp[o++] = idx[b++];
    memcpy(idx, tmp, (size_t)m * sizeof(int64_t));
}

/*
 * One joint move. Writes the moves as (robot, from, to) triples into moved (3 * n) and the cells of the
 * robots that wanted to move and stood still into waited (n); returns the number of moves and sets
 * *n_waited. P->tick must already be the new tick.
 */
int64_t pibt_step(Planner *P, int64_t *moved, int64_t *waited, int64_t *n_waited, double *sort_key) {
    int64_t n = P->n;
    int64_t *pos = P->pos, *nxt = P->next, *res = P->reserved, *occ = P->occupant;
    int64_t ns = 0;
    for (int64_t i = 0; i < n; i++) {
        int64_t c = pos[i];
        if (P->busy[i]) {
            nxt[i] = c;
            res[c] = i;
        } else if (c != P->goal[i]) {
            if (!P->parking[i]) P->priority[i] += 1.0;
            P->seeking[ns++] = i;
        }
    }
    if (ns) {
        for (int64_t j = 0; j < ns; j++) {
            int64_t i = P->seeking[j];
            sort_key[i] = P->priority[i] + P->urgent[pos[i]];
        }
        sort_desc(P->seeking, P->order_tmp, sort_key, ns);
        for (int64_t j = 0; j < ns; j++) {
            int64_t i = P->seeking[j];
            if (nxt[i] == NOBODY) pibt(P, i, 0, 0);
        }
    }
    int64_t nm = 0;
    for (int64_t i = 0; i < n; i++) {
        int64_t v = nxt[i];
        if (v == NOBODY) continue;
        int64_t c = pos[i];
        res[v] = NOBODY;
        res[c] = NOBODY;
        nxt[i] = NOBODY;
        if (v != c) {
            moved[3 * nm] = i;
            moved[3 * nm + 1] = c;
            moved[3 * nm + 2] = v;
            nm++;
            if (occ[c] == i) occ[c] = NOBODY;
        }
    }
    for (int64_t j = 0; j < nm; j++) {
        int64_t i = moved[3 * j], v = moved[3 * j + 2];
        occ[v] = i;
        pos[i] = v;
    }
    *n_waited = 0;
    if (ns && nm < ns) {
        for (int64_t j = 0; j < nm; j++) P->moved_flag[moved[3 * j]] = 1;
        for (int64_t j = 0; j < ns; j++) {
            int64_t i = P->seeking[j];
            if (!P->moved_flag[i]) waited[(*n_waited)++] = pos[i];
        }
        for (int64_t j = 0; j < nm; j++) P->moved_flag[moved[3 * j]] = 0;
    }
    return nm;
}
