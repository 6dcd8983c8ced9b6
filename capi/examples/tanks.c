/* bel from C: fault diagnosis on the two coupled tanks. A seeded run is drawn from the model,
   its sensors are filtered with Lerner's tracker (hybrid:20), and the last step's fault
   marginals and level estimates are printed beside the truth; then a batch of 64 runs is
   tracked in one call.

   cc examples/tanks.c -Iinclude -L../target/release -lbelc -o tanks
   LD_LIBRARY_PATH=../target/release ./tanks ../data/bayesian-networks/dbn/two_tanks.json */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "bel.h"

static int fail(const char *what, BelStatus status) {
    fprintf(stderr, "%s failed (%d): %s\n", what, (int)status, bel_last_error());
    return 1;
}

int main(int argc, char **argv) {
    const char *path = argc > 1 ? argv[1] : "data/bayesian-networks/dbn/two_tanks.json";
    BelHybrid *tanks = NULL;
    BelStatus s = bel_hybrid_open(path, &tanks);
    if (s != BEL_STATUS_OK) return fail("bel_hybrid_open", s);

    /* A slice's discrete evidence is the nd variables, then the model's softmax sensors; the
       marginals are the variables' only. */
    size_t nd = bel_hybrid_discrete(tanks), nc = bel_hybrid_continuous(tanks), per_step = 0;
    size_t ne = nd + bel_hybrid_sensors(tanks);
    for (size_t v = 0; v < nd; v++) per_step += bel_hybrid_states(tanks, v);
    const size_t steps = 40;
    const uint64_t seed = 11;

    /* The whole run (the truth) and what the sensors show of it. */
    int64_t *truth_d = malloc(steps * ne * sizeof *truth_d), *seen_d = malloc(steps * ne * sizeof *seen_d);
    double *truth_c = malloc(steps * nc * sizeof *truth_c), *seen_c = malloc(steps * nc * sizeof *seen_c);
    if ((s = bel_hybrid_sample(tanks, seed, steps, false, truth_d, truth_c)) ||
        (s = bel_hybrid_sample(tanks, seed, steps, true, seen_d, seen_c)))
        return fail("bel_hybrid_sample", s);

    double *marginals = malloc(steps * per_step * sizeof *marginals), log_lik;
    double *means = malloc(steps * nc * sizeof *means), *vars = malloc(steps * nc * sizeof *vars);
    if ((s = bel_hybrid_track(tanks, NULL, "hybrid:20", 1, 1, steps, seen_d, seen_c, marginals, steps * per_step,
                              means, vars, &log_lik)))
        return fail("bel_hybrid_track", s);
    printf("log-likelihood = %.12f\n", log_lik);
    const size_t last = steps - 1;
    size_t at = last * per_step;
    for (size_t v = 0; v < nd; v++) {
        printf("P(%s = %s | sensors) = %.12f (true: %s)\n", bel_hybrid_discrete_name(tanks, v, SIZE_MAX),
               bel_hybrid_discrete_name(tanks, v, 1), marginals[at + 1],
               bel_hybrid_discrete_name(tanks, v, (size_t)truth_d[last * ne + v]));
        at += bel_hybrid_states(tanks, v);
    }
    for (size_t c = 0; c < nc; c++)
        printf("E[%s] = %.12f sd %.6f (true: %.6f)\n", bel_hybrid_continuous_name(tanks, c), means[last * nc + c],
               sqrt(vars[last * nc + c]), truth_c[last * nc + c]);

    /* A batch: 64 seeded runs, tracked in parallel in one call. */
    const size_t runs = 64;
    int64_t *batch_d = malloc(runs * steps * ne * sizeof *batch_d);
    double *batch_c = malloc(runs * steps * nc * sizeof *batch_c);
    for (size_t r = 0; r < runs; r++)
        if ((s = bel_hybrid_sample(tanks, 100 + r, steps, true, batch_d + r * steps * ne, batch_c + r * steps * nc)))
            return fail("bel_hybrid_sample (batch)", s);
    double *batch_m = malloc(runs * steps * per_step * sizeof *batch_m), *logs = malloc(runs * sizeof *logs);
    double *batch_mean = malloc(runs * steps * nc * sizeof *batch_mean), *batch_var = malloc(runs * steps * nc * sizeof *batch_var);
    BelEngine *cpu = NULL;
    if ((s = bel_engine_new("cpu", &cpu))) return fail("bel_engine_new", s);
    if ((s = bel_hybrid_track(tanks, cpu, "prune:5", 1, runs, steps, batch_d, batch_c, batch_m, runs * steps * per_step,
                              batch_mean, batch_var, logs)))
        return fail("bel_hybrid_track (batch)", s);
    printf("batch: %zu runs, log-likelihood of run 1 = %.12f\n", runs, logs[1]);

    /* Errors come back as a status and a message, never a crash. */
    s = bel_hybrid_track(tanks, NULL, "hybrid:zero", 1, 1, steps, seen_d, seen_c, marginals, steps * per_step, means,
                         vars, &log_lik);
    printf("bad method: status %d: %s\n", (int)s, bel_last_error());
    seen_d[0] = 5;
    s = bel_hybrid_track(tanks, NULL, "exact", 1, 1, steps, seen_d, seen_c, marginals, steps * per_step, means, vars,
                         &log_lik);
    printf("bad state: status %d: %s\n", (int)s, bel_last_error());

    bel_engine_free(cpu);
    bel_hybrid_free(tanks);
    free(truth_d); free(seen_d); free(truth_c); free(seen_c); free(marginals); free(means); free(vars);
    free(batch_d); free(batch_c); free(batch_m); free(logs); free(batch_mean); free(batch_var);
    return 0;
}
