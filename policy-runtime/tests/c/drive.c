/* Drives the scenario of policy-runtime/tests/c_abi.rs through the C ABI and prints every step,
 * so the test can compare it with the same scenario driven through the Rust API.
 * Usage: drive POLICY.onnx SCENE.geojson */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "vibe_policy.h"

static VibeRoadUser car(uint64_t id, double x, double y, double psi) {
    VibeRoadUser u = {id, 0, 4.5, 1.8, x, y, 6.0 * cos(psi), 6.0 * sin(psi), psi};
    return u;
}

static VibeAgentSpec enter(VibeRoadUser u, uint32_t exit) {
    VibeAgentSpec a = {u, VIBE_GOAL_EXIT, exit, 0.0, 0.0, NAN, NAN};
    return a;
}

/* a double's bits, so the comparison with Rust is exact */
static unsigned long long bits(double v) {
    unsigned long long b;
    memcpy(&b, &v, sizeof b);
    return b;
}

static int fail(const char *what, int rc) {
    char m[1024];
    vibe_policy_last_error(m, sizeof m);
    fprintf(stderr, "%s: code %d: %s\n", what, rc, m);
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: drive POLICY.onnx SCENE.geojson\n");
        return 2;
    }
    /* errors come back as a null handle and a message naming the file */
    if (vibe_policy_load("/nonexistent/policy.onnx", argv[2], 1) != NULL) return fail("loaded a missing policy", 0);
    char m[1024];
    size_t n = vibe_policy_last_error(m, sizeof m);
    if (n == 0 || strstr(m, "/nonexistent/policy") == NULL) return fail("the error does not name the file", 0);
    printf("error: %s\n", m);

    /* a null handle or path is a code, not a crash */
    size_t none = 0;
    if (vibe_policy_step(NULL, NULL, 0, NULL, 0, NULL, 0, &none) != VIBE_INVALID_ARGUMENT) return fail("a null handle", 0);
    if (vibe_policy_load(NULL, argv[2], 1) != NULL) return fail("a null path", 0);
    if (!isnan(vibe_policy_dt(NULL))) return fail("dt of a null handle", 0);

    VibePolicy *p = vibe_policy_load(argv[1], argv[2], 1);
    if (p == NULL) return fail("vibe_policy_load", 0);
    printf("dt %016llx\n", bits(vibe_policy_dt(p)));
    const double pi = 3.14159265358979323846;
    VibeAgentStep out[8];
    size_t len = 0;
    for (int step = 0; step < 60; step++) {
        double t = step * vibe_policy_dt(p);
        VibeRoadUser walker = {100, 3, 0.5, 0.5, -5.0 + 1.2 * t, -12.0, 1.2, 0.0, 0.0};
        VibeAgentSpec entering[3];
        size_t n_entering = 0;
        if (step == 0) {
            entering[n_entering++] = enter(car(1, -40.0, -2.0, 0.0), 2);
            entering[n_entering++] = enter(car(2, -2.0, -40.0, pi / 2), 3);
            entering[n_entering++] = enter(car(3, 40.0, 2.0, pi), 4);
        }
        if (step == 10) entering[n_entering++] = enter(car(4, 2.0, 40.0, -pi / 2), 1);
        if (step == 30 && vibe_policy_remove(p, 1) != VIBE_OK) return fail("remove", 0);
        if (step == 20) {
            /* a buffer too small steps nothing and says what is needed */
            int rc = vibe_policy_step(p, &walker, 1, NULL, 0, out, 1, &len);
            if (rc != VIBE_BUFFER_TOO_SMALL || len != 4) return fail("a small buffer", rc);
            /* a road user twice is refused, naming it */
            /* a NaN position and an unknown class are refused, naming the road user */
            VibeRoadUser lost = walker;
            lost.x = NAN;
            if (vibe_policy_step(p, &lost, 1, NULL, 0, out, 8, &len) != VIBE_REFUSED) return fail("a NaN position", 0);
            lost = walker;
            lost.class_code = 9;
            if (vibe_policy_step(p, &lost, 1, NULL, 0, out, 8, &len) != VIBE_INVALID_ARGUMENT) return fail("class 9", 0);
            vibe_policy_last_error(m, sizeof m);
            if (strstr(m, "road user 100: unknown class code 9") == NULL) return fail("the class message", 0);
            VibeRoadUser twice[2] = {walker, walker};
            rc = vibe_policy_step(p, twice, 2, NULL, 0, out, 8, &len);
            if (rc != VIBE_REFUSED) return fail("a duplicate id", rc);
            vibe_policy_last_error(m, sizeof m);
            printf("refused: %s\n", m);
        }
        int rc = vibe_policy_step(p, &walker, 1, entering, n_entering, out, 8, &len);
        if (rc != VIBE_OK) return fail("vibe_policy_step", rc);
        for (size_t i = 0; i < len; i++) {
            const VibeAgentStep *s = &out[i];
            printf("%d %llu %u%u%u%u %016llx %016llx %016llx %016llx %016llx %016llx %016llx\n", step,
                   (unsigned long long)s->id, s->entered, s->collided, s->offroad, s->at_goal, bits(s->forward),
                   bits(s->left), bits(s->x), bits(s->y), bits(s->vx), bits(s->vy), bits(s->psi));
        }
    }
    vibe_policy_free(p);
    vibe_policy_free(NULL);
    return 0;
}
