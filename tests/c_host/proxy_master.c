/* A co-simulation master in C with no Python in it that runs every FMU in its own forked process, as
 * proxy-mode masters do (OSP libcosim's proxyfmu, and others), for tests/test_c_host.py.
 *
 * usage: proxy_master PLAN
 *
 * PLAN is a text file (written by the test from orchestrator.master's plan for a scene):
 *
 *   steps N H_NS          N communication steps; t_n = (n H_NS) / 1e9 s and h_n = t_{n+1} - t_n, as
 *                         orchestrator.master._steps (integer nanoseconds, like libcosim)
 *   stop T                stop time passed to fmi2SetupExperiment
 *   hold constant|midpoint   input hold (orchestrator/master.py): midpoint extrapolates the held inputs
 *                         to the middle of the step, 1.5 u_n - 0.5 u_{n-1} (u_0 on the first step)
 *   fmu NAME LIB.so RESOURCES_URI GUID     starts an FMU block; the first FMU is the structure (it
 *                         leaves initialization first), the second the thermal FMU
 *   R VR VALUE | I VR VALUE | B VR 0|1 | S VR TEXT     start values, set before fmi2EnterInitializationMode
 *   in K VR...            the FMU's coupled inputs
 *   out K M VR...         its outputs: the first K feed the other FMU's K inputs in order, the rest are
 *                         recorded; M = K + number recorded
 *
 * Coupling: Jacobi (orchestrator.master, run.coupling = "jacobi"). Initialization: structure exit init,
 * its outputs to the thermal inputs, thermal exit init, its outputs to the structural inputs. Each step: both
 * FMUs get the held inputs from the outputs at t_n, both step concurrently (each in its own process), then
 * both report their outputs at t_n+1. stdout: one line per communication point, "t rec1 rec2 ..." (the
 * recorded outputs of the first FMU, then of the second) with %.17g (round-trips a double).
 *
 * Each FMU process dlopens its FMU, instantiates it (loggingOn = true: pythonfmu 0.7.0 logs nothing
 * otherwise), and serves commands over a pipe pair. An FMU that fails (NULL from fmi2Instantiate, an FMI
 * error) or whose process dies (a crash) ends the run with a message on stderr and a nonzero exit status; the
 * master itself never crashes. Exit: 0 done, 2 bad plan, 3 an FMU failed to load or instantiate, 4 an FMI
 * call failed, 5 an FMU process died. The FMU processes leave with _exit (docs/fmus.md: pythonfmu 0.7.0's
 * exit-time double free). */
#include <dlfcn.h>
#include <errno.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>
#include "fmi2Functions.h"
#include "host_logger.h"

#define MAXV 4096

typedef struct { char type; unsigned vr; double real; int integer; char text[256]; } Start;
typedef struct {
    char name[64], lib[4096], uri[4096], guid[128];
    Start starts[512]; int nstart;
    unsigned in[MAXV]; int nin;
    unsigned out[MAXV]; int nout, ncoupled;
    pid_t pid; int to_child, from_child;
} Fmu;

static Fmu fmus[2];
static int nfmu = 0;
static long nsteps = 0, h_ns = 0;
static double stop_time = 0.0;
static int midpoint = 0;

enum { CMD_EXIT_INIT = 1, CMD_SET = 2, CMD_STEP = 3, CMD_GET = 4, CMD_QUIT = 5 };


static int read_all(int fd, void *buf, size_t n) {
    char *p = buf;
    while (n > 0) {
        ssize_t r = read(fd, p, n);
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) return -1;
        p += r; n -= (size_t)r;
    }
    return 0;
}

static int write_all(int fd, const void *buf, size_t n) {
    const char *p = buf;
    while (n > 0) {
        ssize_t w = write(fd, p, n);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return -1;
        p += w; n -= (size_t)w;
    }
    return 0;
}

/* ---------------------------------------------------------------- the FMU process */
static fmi2InstantiateTYPE *fmi2Instantiate_;
static fmi2SetupExperimentTYPE *fmi2SetupExperiment_;
static fmi2EnterInitializationModeTYPE *fmi2EnterInitializationMode_;
static fmi2ExitInitializationModeTYPE *fmi2ExitInitializationMode_;
static fmi2SetRealTYPE *fmi2SetReal_;
static fmi2GetRealTYPE *fmi2GetReal_;
static fmi2SetIntegerTYPE *fmi2SetInteger_;
static fmi2SetBooleanTYPE *fmi2SetBoolean_;
static fmi2SetStringTYPE *fmi2SetString_;
static fmi2DoStepTYPE *fmi2DoStep_;
static fmi2TerminateTYPE *fmi2Terminate_;
static fmi2FreeInstanceTYPE *fmi2FreeInstance_;

#define LOAD(f) if (!(f##_ = dlsym(lib, #f))) { fprintf(stderr, "%s: the FMU binary lacks %s\n", m->name, #f); return 3; }

static int load(Fmu *m) {
    void *lib = dlopen(m->lib, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s: the FMU binary does not load: %s\n", m->name, dlerror()); return 3; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2SetInteger)
    LOAD(fmi2SetBoolean) LOAD(fmi2SetString) LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    return 0;
}

static void serve(Fmu *m, int in_fd, int out_fd) {
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    int status = load(m);
    if (status) goto report;
    c = fmi2Instantiate_(m->name, fmi2CoSimulation, m->guid, m->uri, &cb, fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "%s: fmi2Instantiate returned NULL\n", m->name); status = 3; goto report; }
    status = 4;
    if (fmi2SetupExperiment_(c, fmi2False, 0.0, 0.0, fmi2True, stop_time) > fmi2Warning) goto report;
    for (int i = 0; i < m->nstart; i++) {
        Start *s = &m->starts[i];
        fmi2ValueReference vr = s->vr;
        fmi2Status st = fmi2OK;
        if (s->type == 'R') st = fmi2SetReal_(c, &vr, 1, &s->real);
        else if (s->type == 'I') st = fmi2SetInteger_(c, &vr, 1, &s->integer);
        else if (s->type == 'B') { fmi2Boolean b = s->integer ? fmi2True : fmi2False; st = fmi2SetBoolean_(c, &vr, 1, &b); }
        else { fmi2String t = s->text; st = fmi2SetString_(c, &vr, 1, &t); }
        if (st > fmi2Warning) { fprintf(stderr, "%s: setting start value vr %u failed\n", m->name, vr); goto report; }
    }
    if (fmi2EnterInitializationMode_(c) > fmi2Warning) goto report;
    status = 0;
report:
    if (write_all(out_fd, &status, sizeof status) || status) { fflush(stderr); _exit(status ? status : 5); }
    static double values[MAXV];
    for (;;) {
        int cmd;
        if (read_all(in_fd, &cmd, sizeof cmd)) break;
        fmi2Status st = fmi2OK;
        if (cmd == CMD_EXIT_INIT) {
            st = fmi2ExitInitializationMode_(c);
        } else if (cmd == CMD_SET) {
            if (read_all(in_fd, values, sizeof(double) * m->nin)) break;
            st = fmi2SetReal_(c, m->in, m->nin, values);
        } else if (cmd == CMD_STEP) {
            double th[2];
            if (read_all(in_fd, th, sizeof th)) break;
            st = fmi2DoStep_(c, th[0], th[1], fmi2True);
        } else if (cmd == CMD_GET) {
            st = fmi2GetReal_(c, m->out, m->nout, values);
        } else {
            fmi2Terminate_(c);
            fmi2FreeInstance_(c);
            st = fmi2OK;
        }
        int reply = st > fmi2Warning ? 4 : 0;
        if (write_all(out_fd, &reply, sizeof reply)) break;
        if (cmd == CMD_GET && !reply && write_all(out_fd, values, sizeof(double) * m->nout)) break;
        if (cmd == CMD_QUIT || reply) break;
    }
    fflush(stdout);
    fflush(stderr);
    _exit(0);
}

/* ---------------------------------------------------------------- the master */
static const char *what_happened(Fmu *m) {
    static char text[256];
    int ws;
    if (waitpid(m->pid, &ws, 0) == m->pid) {
        if (WIFSIGNALED(ws)) snprintf(text, sizeof text, "its process died of signal %d (%s)", WTERMSIG(ws), strsignal(WTERMSIG(ws)));
        else snprintf(text, sizeof text, "its process exited with status %d", WEXITSTATUS(ws));
    } else snprintf(text, sizeof text, "its process is gone");
    return text;
}

static int reply(Fmu *m, const char *what) {
    int r;
    if (read_all(m->from_child, &r, sizeof r)) {
        fprintf(stderr, "proxy_master: FMU %s: no reply to %s: %s\n", m->name, what, what_happened(m));
        return 5;
    }
    if (r) fprintf(stderr, "proxy_master: FMU %s: %s failed (status %d)\n", m->name, what, r);
    return r;
}

static int send_cmd(Fmu *m, int cmd, const void *payload, size_t n) {
    if (write_all(m->to_child, &cmd, sizeof cmd) || (n && write_all(m->to_child, payload, n))) {
        fprintf(stderr, "proxy_master: FMU %s: cannot send a command: %s\n", m->name, what_happened(m));
        return 5;
    }
    return 0;
}

static int get_outputs(Fmu *m, double *y) {
    int r = send_cmd(m, CMD_GET, NULL, 0);
    if (!r) r = reply(m, "fmi2GetReal");
    if (!r && read_all(m->from_child, y, sizeof(double) * m->nout)) {
        fprintf(stderr, "proxy_master: FMU %s: outputs lost: %s\n", m->name, what_happened(m));
        r = 5;
    }
    return r;
}

static int parse_plan(const char *path) {
    FILE *f = fopen(path, "r");
    if (!f) { perror(path); return 2; }
    char line[1 << 16];
    Fmu *m = NULL;
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\n")] = 0;
        char *tok = strtok(line, " ");
        if (!tok || tok[0] == '#') continue;
        if (!strcmp(tok, "steps")) { nsteps = atol(strtok(NULL, " ")); h_ns = atol(strtok(NULL, " ")); }
        else if (!strcmp(tok, "stop")) stop_time = strtod(strtok(NULL, " "), NULL);
        else if (!strcmp(tok, "hold")) midpoint = !strcmp(strtok(NULL, " "), "midpoint");
        else if (!strcmp(tok, "fmu")) {
            if (nfmu == 2) { fprintf(stderr, "plan: more than two FMUs\n"); return 2; }
            m = &fmus[nfmu++];
            snprintf(m->name, sizeof m->name, "%s", strtok(NULL, " "));
            snprintf(m->lib, sizeof m->lib, "%s", strtok(NULL, " "));
            snprintf(m->uri, sizeof m->uri, "%s", strtok(NULL, " "));
            snprintf(m->guid, sizeof m->guid, "%s", strtok(NULL, " "));
        } else if (m && strlen(tok) == 1 && strchr("RIBS", tok[0])) {
            Start *s = &m->starts[m->nstart++];
            s->type = tok[0];
            s->vr = (unsigned)strtoul(strtok(NULL, " "), NULL, 10);
            char *rest = strtok(NULL, "");
            if (!rest) rest = "";
            if (s->type == 'R') s->real = strtod(rest, NULL);
            else if (s->type == 'S') snprintf(s->text, sizeof s->text, "%s", rest);
            else s->integer = atoi(rest);
        } else if (m && !strcmp(tok, "in")) {
            m->nin = atoi(strtok(NULL, " "));
            for (int i = 0; i < m->nin; i++) m->in[i] = (unsigned)strtoul(strtok(NULL, " "), NULL, 10);
        } else if (m && !strcmp(tok, "out")) {
            m->ncoupled = atoi(strtok(NULL, " "));
            m->nout = atoi(strtok(NULL, " "));
            for (int i = 0; i < m->nout; i++) m->out[i] = (unsigned)strtoul(strtok(NULL, " "), NULL, 10);
        } else { fprintf(stderr, "plan: cannot read '%s'\n", tok); return 2; }
    }
    fclose(f);
    if (nfmu != 2 || nsteps <= 0 || h_ns <= 0 || fmus[0].ncoupled != fmus[1].nin || fmus[1].ncoupled != fmus[0].nin) {
        fprintf(stderr, "plan: need two FMUs whose coupled outputs match the other's inputs, and steps\n");
        return 2;
    }
    return 0;
}

static void hold(const double *y, double *u_prev, double *u, int n, int first) {
    for (int i = 0; i < n; i++) {
        double now = y[i];
        u[i] = (midpoint && !first) ? 1.5 * now - 0.5 * u_prev[i] : now;
        u_prev[i] = now;
    }
}

static int finish(int status) {
    for (int k = 0; k < nfmu; k++) {
        if (fmus[k].pid > 0) {
            if (status == 0 && !send_cmd(&fmus[k], CMD_QUIT, NULL, 0)) reply(&fmus[k], "fmi2Terminate");
            close(fmus[k].to_child);
            close(fmus[k].from_child);
            int ws;
            waitpid(fmus[k].pid, &ws, 0);
        }
    }
    fflush(stdout);
    return status;
}

int main(int argc, char **argv) {
    if (argc != 2) { fprintf(stderr, "usage: %s PLAN\n", argv[0]); return 2; }
    int r = parse_plan(argv[1]);
    if (r) return r;
    signal(SIGPIPE, SIG_IGN);          /* a dead FMU process is reported, not fatal to the master */
    for (int k = 0; k < 2; k++) {
        int down[2], up[2];
        if (pipe(down) || pipe(up)) { perror("pipe"); return 2; }
        fflush(stdout);
        fflush(stderr);
        pid_t pid = fork();
        if (pid < 0) { perror("fork"); return 2; }
        if (pid == 0) {
            close(down[1]); close(up[0]);
            for (int j = 0; j < k; j++) { close(fmus[j].to_child); close(fmus[j].from_child); }
            serve(&fmus[k], down[0], up[1]);
        }
        close(down[0]); close(up[1]);
        fmus[k].pid = pid; fmus[k].to_child = down[1]; fmus[k].from_child = up[0];
    }
    Fmu *s = &fmus[0], *t = &fmus[1];
    for (int k = 0; k < 2; k++)                  /* both instantiate and initialise concurrently */
        if ((r = reply(&fmus[k], "instantiation and initialization"))) return finish(r);
    static double ys[MAXV], yt[MAXV], us[MAXV], ut[MAXV], us_prev[MAXV], ut_prev[MAXV];
    if ((r = send_cmd(s, CMD_EXIT_INIT, NULL, 0)) || (r = reply(s, "fmi2ExitInitializationMode"))) return finish(r);
    if ((r = get_outputs(s, ys))) return finish(r);
    if ((r = send_cmd(t, CMD_SET, ys, sizeof(double) * t->nin)) || (r = reply(t, "fmi2SetReal"))) return finish(r);
    if ((r = send_cmd(t, CMD_EXIT_INIT, NULL, 0)) || (r = reply(t, "fmi2ExitInitializationMode"))) return finish(r);
    if ((r = get_outputs(t, yt))) return finish(r);
    if ((r = send_cmd(s, CMD_SET, yt, sizeof(double) * s->nin)) || (r = reply(s, "fmi2SetReal"))) return finish(r);

    printf("%.17g", 0.0);
    for (int i = s->ncoupled; i < s->nout; i++) printf(" %.17g", ys[i]);
    for (int i = t->ncoupled; i < t->nout; i++) printf(" %.17g", yt[i]);
    printf("\n");
    for (long n = 0; n < nsteps; n++) {
        double tn = (double)(n * h_ns) / 1e9, tn1 = (double)((n + 1) * h_ns) / 1e9;
        double th[2] = {tn, tn1 - tn};
        hold(ys, ut_prev, ut, t->nin, n == 0);   /* structure -> thermal */
        hold(yt, us_prev, us, s->nin, n == 0);   /* thermal -> structure */
        if ((r = send_cmd(t, CMD_SET, ut, sizeof(double) * t->nin)) || (r = reply(t, "fmi2SetReal"))) return finish(r);
        if ((r = send_cmd(s, CMD_SET, us, sizeof(double) * s->nin)) || (r = reply(s, "fmi2SetReal"))) return finish(r);
        if ((r = send_cmd(t, CMD_STEP, th, sizeof th)) || (r = send_cmd(s, CMD_STEP, th, sizeof th))) return finish(r);
        int rt = reply(t, "fmi2DoStep"), rs = reply(s, "fmi2DoStep");
        if ((r = rt ? rt : rs)) return finish(r);
        if ((r = get_outputs(t, yt)) || (r = get_outputs(s, ys))) return finish(r);
        printf("%.17g", tn1);
        for (int i = s->ncoupled; i < s->nout; i++) printf(" %.17g", ys[i]);
        for (int i = t->ncoupled; i < t->nout; i++) printf(" %.17g", yt[i]);
        printf("\n");
    }
    return finish(0);
}
