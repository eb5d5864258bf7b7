/* The C ABI end to end: train the built-in scene for a few steps, cancel
 * training from another thread, render a view, check it is not blank, mesh
 * a timestamp, exercise the error paths, free everything.
 * Usage: c_api SCRATCH_FOLDER. Exit status 0 on success. */
#include "st2dgs.h"

#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CHECK(call)                                                                        \
    do {                                                                                   \
        int status_ = (call);                                                              \
        if (status_ != ST2DGS_OK) {                                                        \
            fprintf(stderr, "%s:%d: %s -> %d: %s\n", __FILE__, __LINE__, #call, status_,   \
                    st2dgs_last_error());                                                  \
            return 1;                                                                      \
        }                                                                                  \
    } while (0)

#define EXPECT(cond)                                                                       \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            fprintf(stderr, "%s:%d: expected %s\n", __FILE__, __LINE__, #cond);            \
            return 1;                                                                      \
        }                                                                                  \
    } while (0)

static int on_progress(void *user, const st2dgs_progress *p) {
    int *calls = (int *)user;
    ++*calls;
    return p->iteration >= p->total; /* never cancels before the end */
}

/* A long step on one thread, cancelled from another once it has begun. */
struct canceller {
    st2dgs_trainer *trainer;
    atomic_int started;
    int status;
};

static int mark_started(void *user, const st2dgs_progress *p) {
    (void)p;
    atomic_store(&((struct canceller *)user)->started, 1);
    return 0;
}

static void *cancel_once_started(void *user) {
    struct canceller *c = user;
    while (!atomic_load(&c->started)) sched_yield();
    c->status = st2dgs_trainer_cancel(c->trainer);
    return NULL;
}

/* A cancel sent before a step stops that step (and only that one); one sent
 * from another thread stops the running step. */
static int cancels(st2dgs_dataset *data) {
    st2dgs_trainer *trainer = NULL;
    CHECK(st2dgs_trainer_create(data, "{\"preset\": \"quick\", \"warmup_iterations\": 100000}", &trainer));
    uint64_t done = 0, total = 0;
    CHECK(st2dgs_trainer_cancel(trainer));
    EXPECT(st2dgs_trainer_step(trainer, 5, NULL, NULL) == ST2DGS_CANCELLED);
    CHECK(st2dgs_trainer_progress(trainer, &done, &total));
    EXPECT(done == 0);
    CHECK(st2dgs_trainer_step(trainer, 2, NULL, NULL));
    struct canceller c = {trainer, 0, -1};
    pthread_t thread;
    EXPECT(pthread_create(&thread, NULL, cancel_once_started, &c) == 0);
    int status = st2dgs_trainer_step(trainer, 100000, mark_started, &c);
    EXPECT(pthread_join(thread, NULL) == 0);
    EXPECT(status == ST2DGS_CANCELLED && c.status == ST2DGS_OK);
    CHECK(st2dgs_trainer_progress(trainer, &done, &total));
    printf("cancelled from another thread after %llu of %llu iterations\n", (unsigned long long)done,
           (unsigned long long)total);
    EXPECT(done > 2 && done < total);
    st2dgs_trainer_destroy(trainer);
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s SCRATCH_FOLDER\n", argv[0]);
        return 2;
    }
    char scene[4096], model_path[4096], ply_path[4096], missing[4096];
    snprintf(scene, sizeof scene, "%s/scene", argv[1]);
    snprintf(model_path, sizeof model_path, "%s/model.bin", argv[1]);
    snprintf(ply_path, sizeof ply_path, "%s/frame.ply", argv[1]);
    snprintf(missing, sizeof missing, "%s/no-such-dataset", argv[1]);

    st2dgs_context *ctx = NULL;
    CHECK(st2dgs_context_create(NULL, 1, &ctx));

    /* Error paths: null handles, a missing folder, a folder that is not a
     * dataset, bad config JSON. */
    st2dgs_dataset *bad = NULL;
    EXPECT(st2dgs_dataset_open(NULL, scene, 0, &bad) == ST2DGS_INVALID_ARGUMENT);
    EXPECT(strstr(st2dgs_last_error(), "context") != NULL);
    EXPECT(st2dgs_dataset_open(ctx, missing, 0, &bad) == ST2DGS_IO && bad == NULL);
    EXPECT(strstr(st2dgs_last_error(), "no-such-dataset") != NULL);
    EXPECT(st2dgs_dataset_open(ctx, argv[1], 0, &bad) == ST2DGS_DATA && bad == NULL);
    EXPECT(strstr(st2dgs_last_error(), "not a dataset folder") != NULL);
    EXPECT(st2dgs_dataset_open(ctx, missing, 1, &bad) == ST2DGS_INVALID_ARGUMENT && bad == NULL);
    EXPECT(strstr(st2dgs_last_error(), "max_side 1") != NULL);
    EXPECT(st2dgs_trainer_step(NULL, 1, NULL, NULL) == ST2DGS_INVALID_ARGUMENT);

    st2dgs_dataset *data = NULL;
    CHECK(st2dgs_dataset_builtin(ctx, scene, &data));
    uint32_t views = 0;
    CHECK(st2dgs_dataset_view_count(data, &views));
    EXPECT(views == 32);

    st2dgs_trainer *trainer = NULL;
    EXPECT(st2dgs_trainer_create(data, "{\"iterations\": 10, \"colour\": 1}", &trainer) == ST2DGS_CONFIG);
    EXPECT(strstr(st2dgs_last_error(), "colour") != NULL && trainer == NULL);
    EXPECT(st2dgs_trainer_create(data, "{not json", &trainer) == ST2DGS_CONFIG);
    CHECK(st2dgs_trainer_create(data,
                                "{\"preset\": \"quick\", \"warmup_iterations\": 30, \"iterations\": 30, "
                                "\"densify_from\": 10, \"densify_every\": 10}",
                                &trainer));
    EXPECT(cancels(data) == 0);
    int calls = 0;
    CHECK(st2dgs_trainer_step(trainer, 40, on_progress, &calls));
    EXPECT(calls == 40);
    CHECK(st2dgs_trainer_step(trainer, 100, NULL, NULL));
    uint64_t done = 0, total = 0;
    CHECK(st2dgs_trainer_progress(trainer, &done, &total));
    EXPECT(done == 60 && total == 60);

    st2dgs_model *model = NULL;
    CHECK(st2dgs_trainer_model(trainer, &model));
    st2dgs_camera cam;
    CHECK(st2dgs_dataset_camera(data, 0, &cam));
    size_t n = 4u * cam.width * cam.height;
    float *rgba = malloc(n * sizeof(float));
    EXPECT(st2dgs_model_render(model, &cam, 0.5f, rgba, n - 1) == ST2DGS_INVALID_ARGUMENT);
    CHECK(st2dgs_model_render(model, &cam, 0.5f, rgba, n));
    double coverage = 0.0, colour = 0.0;
    for (size_t i = 0; i < n; i += 4) {
        colour += rgba[i] + rgba[i + 1] + rgba[i + 2];
        coverage += rgba[i + 3];
    }
    printf("rendered %ux%u: mean alpha %.3f, mean colour %.3f\n", cam.width, cam.height, coverage / (n / 4),
           colour / (3 * (n / 4)));
    EXPECT(coverage / (n / 4) > 0.05 && colour > 0.0);

    /* Save, load, render the same image. */
    CHECK(st2dgs_model_save(model, model_path));
    st2dgs_model *loaded = NULL;
    CHECK(st2dgs_model_load(ctx, model_path, &loaded));
    float *again = malloc(n * sizeof(float));
    CHECK(st2dgs_model_render(loaded, &cam, 0.5f, again, n));
    EXPECT(memcmp(rgba, again, n * sizeof(float)) == 0);
    CHECK(st2dgs_model_export_ply(loaded, 0.25f, ply_path));

    st2dgs_mesh *mesh = NULL;
    CHECK(st2dgs_model_mesh(loaded, data, 0.5f, 32, &mesh));
    const float *xyz = NULL;
    const uint32_t *tris = NULL;
    size_t nv = 0, nt = 0;
    CHECK(st2dgs_mesh_vertices(mesh, &xyz, &nv));
    CHECK(st2dgs_mesh_triangles(mesh, &tris, &nt));
    printf("mesh: %zu vertices, %zu triangles\n", nv, nt);
    EXPECT(nt > 0 && xyz != NULL);
    for (size_t i = 0; i < 3 * nt; ++i) EXPECT(tris[i] < nv);

    free(rgba);
    free(again);
    st2dgs_mesh_destroy(mesh);
    st2dgs_model_destroy(loaded);
    st2dgs_model_destroy(model);
    st2dgs_trainer_destroy(trainer);
    st2dgs_dataset_destroy(data);
    st2dgs_context_destroy(ctx);
    st2dgs_context_destroy(NULL);
    printf("c_api: ok\n");
    return 0;
}
