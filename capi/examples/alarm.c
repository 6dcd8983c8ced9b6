/* bel from C: the ALARM network's posterior given a high heart rate and low oxygen
   saturation, then a batch of 1,000 cases on the CPU engine.

   cc examples/alarm.c -Iinclude -L../target/release -lbelc -o alarm
   LD_LIBRARY_PATH=../target/release ./alarm ../data/bayesian-networks/alarm.bif */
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
    const char *path = argc > 1 ? argv[1] : "data/bayesian-networks/alarm.bif";
    BelNetwork *net = NULL;
    BelStatus s = bel_network_open(path, &net);
    if (s != BEL_STATUS_OK) return fail("bel_network_open", s);

    size_t nv = bel_network_variables(net), total = 0;
    for (size_t v = 0; v < nv; v++) total += bel_network_states(net, v);
    int64_t *evidence = malloc(nv * sizeof *evidence);
    for (size_t v = 0; v < nv; v++) evidence[v] = -1;
    size_t hr, sao2, lvf;
    if ((s = bel_network_find(net, "HR", &hr)) || (s = bel_network_find(net, "SAO2", &sao2)) ||
        (s = bel_network_find(net, "LVFAILURE", &lvf)))
        return fail("bel_network_find", s);
    evidence[hr] = 2;   /* HIGH */
    evidence[sao2] = 0; /* LOW */

    double *marginals = malloc(total * sizeof *marginals), log_p;
    if ((s = bel_infer(net, NULL, evidence, 1, marginals, total, &log_p))) return fail("bel_infer", s);
    size_t at = 0;
    for (size_t v = 0; v < lvf; v++) at += bel_network_states(net, v);
    printf("log P(e) = %.12f\n", log_p);
    for (size_t k = 0; k < bel_network_states(net, lvf); k++)
        printf("P(%s = %s | e) = %.12f\n", bel_network_name(net, lvf, SIZE_MAX), bel_network_name(net, lvf, k),
               marginals[at + k]);

    /* A batch: 1,000 cases with HR cycling through its states. */
    size_t cases = 1000;
    int64_t *batch = malloc(cases * nv * sizeof *batch);
    double *many = malloc(cases * total * sizeof *many), *logs = malloc(cases * sizeof *logs);
    for (size_t i = 0; i < cases * nv; i++) batch[i] = -1;
    for (size_t i = 0; i < cases; i++) batch[i * nv + hr] = (int64_t)(i % bel_network_states(net, hr));
    BelEngine *cpu = NULL;
    if ((s = bel_engine_new("cpu", &cpu))) return fail("bel_engine_new", s);
    if ((s = bel_infer(net, cpu, batch, cases, many, cases * total, logs))) return fail("bel_infer (batch)", s);
    printf("batch: %zu cases, log P(HR = %s) = %.12f\n", cases, bel_network_name(net, hr, 1), logs[1]);

    /* Errors come back as a status and a message, never a crash. */
    evidence[hr] = 7;
    s = bel_infer(net, NULL, evidence, 1, marginals, total, &log_p);
    printf("bad state: status %d: %s\n", (int)s, bel_last_error());

    bel_engine_free(cpu);
    bel_network_free(net);
    free(evidence); free(marginals); free(batch); free(many); free(logs);
    return 0;
}
