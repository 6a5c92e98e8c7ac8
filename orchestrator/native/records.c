/* frictwin's record layout: a batch of JSON messages laid out as MCAP message records in C.
 *
 * Python (orchestrator.logs.messages.ChunkEncoder) formats every float of a batch with orjson
 * in one call: ``body`` is that text, one list of the values row by row, separated by commas
 * (every float the shortest text that reads back to it; the few tokens whose text must be
 * Python's repr instead come as ``swaps``). ``frictwin_records_layout`` writes, per row and
 * channel, the record head (opcode, length, channel, sequence 0, log time = publish time = the
 * row's stamp) and the channel's message: the literal pieces of its template with the row's
 * tokens between them. No number is formatted here; the bytes are those of the Python layout.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

enum { MESSAGE_OPCODE = 0x05, HEAD = 31 };

int frictwin_records_version(void) { return 1; }

static void put_u64(uint8_t *at, uint64_t v) {
    for (int i = 0; i < 8; i++) at[i] = (uint8_t)(v >> (8 * i));
}

/* The records of ``rows`` rows into ``out`` (``capacity`` bytes); each record's offset into
 * ``starts`` (rows x channels). Channel c has ``tokens[c]`` values and tokens[c] + 1 literal
 * pieces (``pieces``: every channel's, in order; piece p is literals[at[p] : at[p + 1]]).
 * Token k of the batch is the text up to the next comma of ``body``, or swap_text[swap_start[j] :
 * swap_start[j + 1]] when swap_at[j] == k (``swap_at`` ascending). Returns the bytes written,
 * or -1 when they would not fit or the body holds fewer tokens than the rows need. */
int64_t frictwin_records_layout(uint8_t *out, int64_t capacity, const uint8_t *body, int64_t body_len,
                                const int64_t *swap_at, const int64_t *swap_start, const uint8_t *swap_text,
                                int64_t n_swap, int64_t rows, const uint64_t *stamps, int64_t channels,
                                const uint16_t *ids, const int64_t *tokens, const uint8_t *literals,
                                const int64_t *at, int64_t *starts) {
    int64_t pos = 0, bp = 0, token = 0, swap = 0;
    if (body_len < 2) return -1;
    body++;          /* the list's brackets */
    body_len -= 2;
    for (int64_t r = 0; r < rows; r++) {
        int64_t piece = 0;
        for (int64_t c = 0; c < channels; c++) {
            int64_t start = pos;
            if (pos + HEAD > capacity) return -1;
            memset(out + pos, 0, HEAD);
            out[pos] = MESSAGE_OPCODE;
            out[pos + 9] = (uint8_t)ids[c];
            out[pos + 10] = (uint8_t)(ids[c] >> 8);
            put_u64(out + pos + 15, stamps[r]);
            put_u64(out + pos + 23, stamps[r]);
            pos += HEAD;
            for (int64_t i = 0;; i++) {
                int64_t n = at[piece + 1] - at[piece];
                if (pos + n > capacity) return -1;
                memcpy(out + pos, literals + at[piece], (size_t)n);
                pos += n;
                piece++;
                if (i == tokens[c]) break;
                if (bp > body_len) return -1;
                const uint8_t *comma = memchr(body + bp, ',', (size_t)(body_len - bp));
                int64_t end = comma ? comma - body : body_len;
                const uint8_t *text = body + bp;
                n = end - bp;
                if (swap < n_swap && swap_at[swap] == token) {
                    text = swap_text + swap_start[swap];
                    n = swap_start[swap + 1] - swap_start[swap];
                    swap++;
                }
                if (pos + n > capacity) return -1;
                memcpy(out + pos, text, (size_t)n);
                pos += n;
                bp = end + 1;
                token++;
            }
            put_u64(out + start + 1, (uint64_t)(pos - start - 9));
            starts[r * channels + c] = start;
        }
    }
    return pos;
}
