/* exchange_block.c -- the loader's fast path: the float64 block the slave publishes (dobcore/fmu/exchange.py), taken
 * after fmi2Instantiate and fmi2Reset and checked against the generated variable table (adob_vars.h) before any of
 * it is used. Part of the loader's translation unit (included by attractor_dob_loader.c). */

/* The exchange block (dobcore/fmu/exchange.py, "Block layout"): n_doubles float64 at base: the values, a header
 * describing them, a trailer (u64 header offset, magic). Checked against the loader's own variable table before
 * any of it is used: magic, version, sizes, and each entry's value reference (a variable of the table, of the
 * entry's type; writable only for an input), slot (inside the values) and uniqueness. 0, and r set up; or -1 with
 * the reason in why (r unchanged). */
#define ADOB_EX_MAGIC "ADOBXCH1"
#define ADOB_EX_VERSION 1u
typedef struct {
    uint32_t version, n_values, n_entries, entry_size;
} adob_ex_head;
typedef struct {
    uint32_t vr, slot, kind, writable;
} adob_ex_entry;

/* shape: a flat list of independent checks of one entry, each with its own message */
static int adob_check_entry(const adob_ex_entry *e, uint32_t n_values, const short *real_slot,
                            const short *bool_slot, char *why, size_t n) {
    if (e->vr >= ADOB_EX_VRS || (int)e->vr >= ADOB_N_VARS) {
        snprintf(why, n, "value reference %u is not in the variable table", e->vr);
        return -1;
    }
    if (e->slot >= n_values || (e->kind != 1 && e->kind != 2) || e->writable > 1) {
        snprintf(why, n, "entry of value reference %u: slot %u (of %u values), kind %u, writable %u is not allowed",
                 e->vr, e->slot, n_values, e->kind, e->writable);
        return -1;
    }
    if (real_slot[e->vr] >= 0 || bool_slot[e->vr] >= 0) {
        snprintf(why, n, "value reference %u is described twice", e->vr);
        return -1;
    }
    const AdobVar *v = &ADOB_VARS[e->vr];
    const char want = e->kind == 1 ? 'R' : 'B';
    if (v->type != want || (e->writable && v->causality != 'i') ||
        (v->causality != 'i' && v->causality != 'o' && v->causality != 'l')) {
        snprintf(why, n, "value reference %u (%s, type %c, causality %c) does not match the entry (kind %u, "
                 "writable %u)", e->vr, v->name, v->type ? v->type : '-', v->causality ? v->causality : '-', e->kind,
                 e->writable);
        return -1;
    }
    return 0;
}

/* the block's trailer and header: where the header is and that it describes this layout; 0 with *off, *h set */
static int adob_check_block_head(uintptr_t base, uint64_t n_doubles, uint64_t *off_out, adob_ex_head *h_out,
                                 char *why, size_t n) {
    const size_t trailer = 16;
    if (base == 0 || base % sizeof(double) != 0 || n_doubles < 4 || n_doubles > 65536) {
        snprintf(why, n, "block at %#lx of %llu float64 is not a block", (unsigned long)base,
                 (unsigned long long)n_doubles);
        return -1;
    }
    const unsigned char *p = (const unsigned char *)base;
    const size_t size = (size_t)n_doubles * sizeof(double);
    uint64_t off;
    memcpy(&off, p + size - trailer, sizeof off);
    if (memcmp(p + size - 8, ADOB_EX_MAGIC, 8) != 0) {
        snprintf(why, n, "no %s trailer (another version of dobcore.fmu.exchange)", ADOB_EX_MAGIC);
        return -1;
    }
    adob_ex_head h;
    if (off % sizeof(double) != 0 || off + sizeof h > size - trailer) {
        snprintf(why, n, "header offset %llu is outside the block of %zu bytes", (unsigned long long)off, size);
        return -1;
    }
    memcpy(&h, p + off, sizeof h);
    if (h.version != ADOB_EX_VERSION || h.entry_size != sizeof(adob_ex_entry) || off != h.n_values * 8ull ||
        h.n_entries > ADOB_EX_VRS || off + sizeof h + (uint64_t)h.n_entries * sizeof(adob_ex_entry) != size - trailer) {
        snprintf(why, n, "header version %u, %u values, %u entries of %u bytes at offset %llu is not layout version "
                 "%u filling the block", h.version, h.n_values, h.n_entries, h.entry_size, (unsigned long long)off,
                 ADOB_EX_VERSION);
        return -1;
    }
    *off_out = off;
    *h_out = h;
    return 0;
}

static int adob_check_exchange(adob_real *r, uintptr_t base, uint64_t n_doubles, char *why, size_t n) {
    uint64_t off;
    adob_ex_head h;
    if (adob_check_block_head(base, n_doubles, &off, &h, why, n) != 0) return -1;
    const unsigned char *p = (const unsigned char *)base;
    short real_slot[ADOB_EX_VRS], bool_slot[ADOB_EX_VRS];
    unsigned char writable[ADOB_EX_VRS];
    for (int i = 0; i < ADOB_EX_VRS; ++i) real_slot[i] = bool_slot[i] = -1;
    memset(writable, 0, sizeof writable);
    for (uint32_t i = 0; i < h.n_entries; ++i) {
        adob_ex_entry e;
        memcpy(&e, p + off + sizeof h + i * sizeof e, sizeof e);
        if (adob_check_entry(&e, h.n_values, real_slot, bool_slot, why, n) != 0) return -1;
        if (e.kind == 1) real_slot[e.vr] = (short)e.slot;
        else bool_slot[e.vr] = (short)e.slot;
        writable[e.vr] = (unsigned char)e.writable;
    }
    memcpy(r->real_slot, real_slot, sizeof real_slot);
    memcpy(r->bool_slot, bool_slot, sizeof bool_slot);
    memcpy(r->real_writable, writable, sizeof writable);
    r->nx = h.n_values;
    r->x = (double *)base;
    return 0;
}

/* Run Python source with the GIL; the result is the str variable `name` copied into out ("" when absent).
 * extra: an optional bytes object bound to `blob` in the namespace. Returns 0 on success. */
static int adob_run_for_str(const char *src, const char *name, PyObj extra, char *out, size_t n) {
    out[0] = '\0';
    int rc = -1;
    PyObj d = py.Dict_New();
    if (d != NULL && py.Dict_SetItemString(d, "__builtins__", py.Eval_GetBuiltins()) == 0 &&
        (extra == NULL || py.Dict_SetItemString(d, "blob", extra) == 0)) {
        PyObj res = py.Run_StringFlags(src, ADOB_PY_FILE_INPUT, d, d, NULL);
        if (res == NULL) {
            py.Err_Clear();
        } else {
            py.DecRef(res);
            PyObj v = py.Dict_GetItemString(d, name);
            const char *vs = v ? py.Unicode_AsUTF8(v) : NULL;
            if (vs != NULL) { adob_strlcpy(out, vs, n); rc = 0; }
            else py.Err_Clear();
        }
    }
    if (d != NULL) py.DecRef(d);
    return rc;
}

/* (address, length) of the block <exchange_module>.take() returns, as two Python ints; 0 on success */
static int adob_take_block(uint64_t *addr, uint64_t *len) {
    char src[512];
    snprintf(src, sizeof src,
             "try:\n"
             "    import importlib\n"
             "    adob_addr, adob_len = importlib.import_module('%s').take()\n"
             "except Exception as e:\n"
             "    adob_addr, adob_len = 0, 0\n",
             g_cfg.exchange_module);
    int rc = -1;
    PyObj d = py.Dict_New();
    if (d != NULL && py.Dict_SetItemString(d, "__builtins__", py.Eval_GetBuiltins()) == 0) {
        PyObj res = py.Run_StringFlags(src, ADOB_PY_FILE_INPUT, d, d, NULL);
        if (res != NULL) {
            py.DecRef(res);
            PyObj a = py.Dict_GetItemString(d, "adob_addr"), l = py.Dict_GetItemString(d, "adob_len");
            if (a != NULL && l != NULL) {
                *addr = py.Long_AsUnsignedLongLong(a);
                *len = py.Long_AsUnsignedLongLong(l);
                rc = 0;
            }
        }
    }
    py.Err_Clear(); /* an int out of range gives (unsigned long long)-1 and an exception: refused below */
    if (d != NULL) py.DecRef(d);
    return rc;
}

/* After pythonfmu made a new slave (fmi2Instantiate, fmi2Reset; g_lock held, same thread): take the exchange block
 * it published and check it. Any failure leaves r->x NULL, i.e. every call is forwarded to pythonfmu; a block that
 * was offered but refused is reported to the owner as a warning (the FMU works, slower). With logging on, the owner
 * is told which files the slave's code was imported from (the FMU's private modules, see
 * harness/build/controller.py private_layout), e.g. "Python code: adob_<tag>.dobcore.fmu.exchange from
 * <resources>/adob_<tag>/dobcore/fmu/exchange.py". */
static void adob_take_exchange(adob_real *r) {
    r->x = NULL;
    if (g_cfg.exchange_module[0] == '\0') return;
    char src[1024], where[ADOB_MSG] = "", why[ADOB_MSG] = "";
    uint64_t addr = 0, len = 0;
    int gil = py.GILState_Ensure();
    int rc = adob_take_block(&addr, &len);
    if (r->owner != NULL && r->owner->logging_on) {
        snprintf(src, sizeof src,
                 "import sys\n"
                 "def _f(n):\n"
                 "    m = sys.modules.get(n)\n"
                 "    return '%%s from %%s' %% (n, getattr(m, '__file__', None) or '(not imported)')\n"
                 "adob_where = 'Python code: ' + '; '.join(_f(n) for n in ('%s', '%s') if n)\n",
                 g_cfg.slave_module, g_cfg.exchange_module);
        if (adob_run_for_str(src, "adob_where", NULL, where, sizeof where) != 0) where[0] = '\0';
    }
    py.GILState_Release(gil);
    if (where[0] != '\0') adob_gate_log(r->owner, fmi2OK, "logEvents", where);
    r->exchange_refused[0] = '\0';
    if (rc == 0 && addr != 0 && adob_check_exchange(r, (uintptr_t)addr, len, why, sizeof why) != 0) {
        snprintf(r->exchange_refused, sizeof r->exchange_refused,
                 "exchange block refused (%s); every call goes through Python", why);
        adob_gate_log(r->owner, fmi2Warning, "logStatusWarning", r->exchange_refused);
    }
}
