/* frictwin runtime: FMU state snapshots and their serialization. A snapshot is the value array
 * and copies of the owned strings (String parameters and inputs); String outputs are recomputed
 * when read. Serialized: a header, v[], then each owned string as a 32-bit length and its bytes. */
#include "fw_runtime.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define M (inst->model)
#define STATE_MAGIC 0x46575331u /* "FWS1" */

/* replace *target by a copy of text; 0 if out of memory */
static int copy_text(char **target, const char *text) {
    char *copy = fw_strdup(text ? text : "");
    if (!copy) return 0;
    free(*target);
    *target = copy;
    return 1;
}

FwStatus fw_state_get(FwInstance *inst, FwState **state) {
    FwState *s = *state;
    size_t i;
    int fresh = !s;
    if (!s) {
        s = (FwState *)calloc(1, sizeof(FwState));
        if (!s) return FW_ERROR;
        s->v = (double *)calloc(M->n_values, sizeof(double));
        s->text = (char **)calloc(M->n_variables, sizeof(char *));
        if (!s->v || !s->text) {
            fw_state_free(s);
            return FW_ERROR;
        }
    }
    memcpy(s->v, inst->v, M->n_values * sizeof(double));
    for (i = 0; i < M->n_variables; i++) {
        if (fw_owns_text(&M->variables[i]) && !copy_text(&s->text[i], inst->text[i])) {
            if (fresh) fw_state_free(s);
            return FW_ERROR;
        }
    }
    s->mode = inst->mode;
    s->dirty = inst->dirty;
    *state = s;
    return FW_OK;
}

FwStatus fw_state_set(FwInstance *inst, const FwState *state) {
    size_t i;
    if (!state) return FW_ERROR;
    for (i = 0; i < M->n_variables; i++)
        if (fw_owns_text(&M->variables[i]) && !copy_text((char **)&inst->text[i], state->text[i])) return FW_ERROR;
    memcpy(inst->v, state->v, M->n_values * sizeof(double));
    inst->mode = state->mode;
    inst->dirty = state->dirty;
    return FW_OK;
}

void fw_state_free(FwState *state) {
    size_t i;
    if (!state) return;
    for (i = 0; state->text && i < fw_model.n_variables; i++) free(state->text[i]);
    free(state->text);
    free(state->v);
    free(state);
}

size_t fw_state_size(const FwInstance *inst, const FwState *state) {
    size_t i, size = 4 * sizeof(uint32_t) + M->n_values * sizeof(double);
    for (i = 0; state && i < M->n_variables; i++)
        if (fw_owns_text(&M->variables[i])) size += sizeof(uint32_t) + strlen(state->text[i]);
    return size;
}

FwStatus fw_state_serialize(FwInstance *inst, const FwState *state, unsigned char *out, size_t size) {
    uint32_t header[4];
    size_t i;
    if (!state || size < fw_state_size(inst, state)) return FW_ERROR;
    header[0] = STATE_MAGIC;
    header[1] = (uint32_t)M->n_values;
    header[2] = (uint32_t)state->mode;
    header[3] = (uint32_t)state->dirty;
    memcpy(out, header, sizeof header);
    out += sizeof header;
    memcpy(out, state->v, M->n_values * sizeof(double));
    out += M->n_values * sizeof(double);
    for (i = 0; i < M->n_variables; i++) {
        uint32_t length;
        if (!fw_owns_text(&M->variables[i])) continue;
        length = (uint32_t)strlen(state->text[i]);
        memcpy(out, &length, sizeof length);
        memcpy(out + sizeof length, state->text[i], length);
        out += sizeof length + length;
    }
    return FW_OK;
}

/* the owned strings of a serialized state into s; 0 unless they fill exactly the `size` bytes at `in` */
static int read_texts(FwInstance *inst, const unsigned char *in, size_t size, FwState *s) {
    size_t i;
    for (i = 0; i < M->n_variables; i++) {
        uint32_t length;
        char *text;
        if (!fw_owns_text(&M->variables[i])) continue;
        if (size < sizeof length) return 0;
        memcpy(&length, in, sizeof length);
        in += sizeof length;
        size -= sizeof length;
        if (length > size || !(text = (char *)malloc((size_t)length + 1))) return 0;
        memcpy(text, in, length);
        text[length] = '\0';
        free(s->text[i]);
        s->text[i] = text;
        in += length;
        size -= length;
    }
    return size == 0;
}

FwStatus fw_state_deserialize(FwInstance *inst, const unsigned char *in, size_t size, FwState **state) {
    uint32_t header[4];
    const size_t fixed = sizeof header + M->n_values * sizeof(double);
    FwState *s = NULL;
    if (size >= sizeof header) memcpy(header, in, sizeof header);
    if (size < fixed || header[0] != STATE_MAGIC || header[1] != M->n_values) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "deserialize: not a serialized %s state (%lu bytes)", M->name,
               (unsigned long)size);
        return FW_ERROR;
    }
    if (fw_state_get(inst, &s) != FW_OK) return FW_ERROR;
    memcpy(s->v, in + sizeof header, M->n_values * sizeof(double));
    s->mode = (FwMode)header[2];
    s->dirty = (int)header[3];
    if (!read_texts(inst, in + fixed, size - fixed, s)) {
        fw_log(inst, FW_ERROR, FW_LOG_ERROR, "deserialize: %s expects %lu bytes, got %lu", M->name,
               (unsigned long)fw_state_size(inst, s), (unsigned long)size);
        fw_state_free(s);
        return FW_ERROR;
    }
    *state = s;
    return FW_OK;
}
