/* jsbnav.autopilots._lockstep: the JSON lockstep's ordinary frames, compiled.

   ArduPilotJSON (ardupilot_json.py) is the lockstep; this is the straight line through it that
   almost every frame takes: the servo frame that follows the last one, from the same ArduPilot,
   at the rate that gets one FDM step, read at once or after a short wait. For such a frame it
   does what the Python path does, in the same order and with the same arithmetic, so that the
   flight, the replies and the counts are the same to the bit (tests/test_lockstep_compiled.py):

     pipelined: the state reached (StateEncoder.encode) sent at once, the answer to the next frame
                (_send_ahead) -> the next frame (_receive) -> taken (_take: its servos,
                FrameClock.advance) -> one step -> the state it reached sent ahead again
     strict:    the reply owed (_reply) -> the next frame -> taken -> one step

   Anything else (a datagram that is not that frame, a wait longer than QUICK_WAIT_S, a send or
   receive that fails, a state that is not finite) returns to Python before it has any effect but
   reading the datagram, which is handed back as `pending` for the Python path to take from there.
   The FDM step and the property reads and writes are the jsbsim package's own callables.

   A FramePath is also the lockstep's state, for both paths: ArduPilotJSON keeps its last frame,
   peer, replies, FrameClock count and timings in this struct's members (FramePath(), before the
   first frame) and binds it to the flight and the socket (bind) to make ordinary frames with
   advance(); nothing is copied in or out. Without this module, ardupilot_json.PythonLockstepState
   stands in, with the same members (tests/test_lockstep_compiled.py checks them).

   Why: at 400 Hz frames the Python path costs about 140 us a frame, three times a JSBSim step,
   and makes jsbnav, not ArduPlane, the lockstep's limit (benchmarks/json_lockstep.py). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

#define N_READS 17          /* ardupilot_json._JSON_FIELDS */
#define MAX_SERVOS 64
#define MAGIC_16 18458
#define MAGIC_32 29569
#define LOCATION_SCALING_M_PER_DEG 0.011131884502145034e7 /* ardupilot_json.LOCATION_SCALING_M_PER_DEG */
#define SEA_LEVEL_DENSITY_KGPM3 1.225

/* What advance() returns: why it stopped. */
enum { DONE = 0, ENDED = 1, PENDING = 2, WAIT = 3, RECV_ERROR = 4, NOT_FINITE = 5 };

typedef struct {
    PyObject_HEAD
    /* fixed by bind() */
    int fd;
    int pipelined;
    PyObject *readers;               /* tuple of N_READS callables: property nodes' get_double_value */
    double factors[N_READS];
    Py_ssize_t n_servos;
    PyObject *setters[MAX_SERVOS];   /* set_double_value of each servo's property */
    int channel[MAX_SERVOS];
    double scale[MAX_SERVOS], offset[MAX_SERVOS], low[MAX_SERVOS], high[MAX_SERVOS];
    PyObject *run;                   /* fdm.run */
    double spin_s, quick_wait_s, turn_weight;
    /* The lockstep's state between frames: the Python path keeps it here too (ArduPilotJSON._state),
       so that there is one of it, which both paths read and write (the members below). */
    double origin_lat, origin_lon, origin_alt;
    long long last_count;            /* -1: no frame yet */
    int rate;
    int owed;
    int ahead;                       /* pipelined: the answer to the next frame has gone to peer */
    double due;                      /* FrameClock._due */
    long long made;                  /* FrameClock.steps */
    double turn_s, replied_at, peer_s, idle_s, longest_silence_s;
    double step_s;                   /* wall time in the frames' FDM steps (fdm.run), for the run's timing */
    long long frames, replies;       /* frames that moved the flight on (not resends), replies sent */
    PyObject *sent;                  /* the last reply sent */
    PyObject *peer;                  /* (host, port): who the frames come from and the replies go to */
    struct sockaddr_in peer_addr;
    PyObject *peer_parsed;           /* the peer object peer_addr was made from */
    PyObject *pending;               /* (datagram, (host, port)) read but not a frame of ours, or None */
    int send_errno;                  /* the first failed send since Python last cleared it */
    int recv_errno;
} FramePath;

static double monotonic_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts); /* time.monotonic()'s clock */
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* Python's float % float (floatobject.c float_rem): the result takes the divisor's sign. */
static double py_mod(double vx, double wx)
{
    double mod = fmod(vx, wx);
    if (mod) {
        if ((wx < 0) != (mod < 0))
            mod += wx;
    } else {
        mod = copysign(0.0, wx);
    }
    return mod;
}

/* '%.<precision>g' % value, appended: Python's own formatter (PyOS_double_to_string), so the text
   is the Python path's by construction. The exact formatter of our own this module had until
   2026-12-24 (format_g; git log -S format_g) wrote a reply 1.5-1.9 us sooner than this one's
   4.5-5.8 us (measured side by side on flight states, median of 21 rounds; 15,800 against 23,300
   instructions a reply, its 17 property reads included, under callgrind): 3-4 % of jsbnav's CPU
   a frame, 1-2 % of a lockstep frame's wall time at 400 Hz: not worth a second float formatter to
   keep exact. */
static int append_float(char **out, char *end, double value, int precision)
{
    char *text = PyOS_double_to_string(value, 'g', precision, 0, NULL);
    if (text == NULL)
        return -1;
    size_t n = strlen(text);
    if (*out + n >= end) {
        PyMem_Free(text);
        PyErr_SetString(PyExc_OverflowError, "reply longer than its buffer");
        return -1;
    }
    memcpy(*out, text, n);
    *out += n;
    PyMem_Free(text);
    return 0;
}

static int append_text(char **out, char *end, const char *text)
{
    size_t n = strlen(text);
    if (*out + n >= end) {
        PyErr_SetString(PyExc_OverflowError, "reply longer than its buffer");
        return -1;
    }
    memcpy(*out, text, n);
    *out += n;
    return 0;
}

/* StateEncoder.encode: a new bytes object; NULL with an exception, or NULL with none set when the
   state is not finite (Python's encoder then raises its FlightError). */
static PyObject *encode(FramePath *self)
{
    double v[N_READS];
    for (int i = 0; i < N_READS; i++) {
        PyObject *r = PyObject_CallNoArgs(PyTuple_GET_ITEM(self->readers, i));
        if (r == NULL)
            return NULL;
        double x = PyFloat_AsDouble(r);
        Py_DECREF(r);
        if (x == -1.0 && PyErr_Occurred())
            return NULL;
        v[i] = x * self->factors[i];
    }
    /* t, p, q, r, ax, ay, az, vn, ve, vd, roll, pitch, yaw, qbar, lat, lon, alt */
    double lat = v[14], lon = v[15], alt = v[16];
    /* ned_from_origin */
    double d_lon = py_mod(lon - self->origin_lon + 180.0, 360.0) - 180.0;
    double c = cos(((lat + self->origin_lat) / 2.0) * (Py_MATH_PI / 180.0)); /* math.radians */
    double scale = c > 0.01 ? c : 0.01; /* max(cos, 0.01): the first when they are equal, the same value */
    if (isnan(c))
        scale = c; /* max(nan, 0.01) is nan */
    double north = (lat - self->origin_lat) * LOCATION_SCALING_M_PER_DEG;
    double east = d_lon * LOCATION_SCALING_M_PER_DEG * scale;
    double down = -(alt - self->origin_alt);
    double qbar = v[13];
    double eas = qbar > 0.0 ? sqrt(2.0 * qbar / SEA_LEVEL_DENSITY_KGPM3) : 0.0;
    double values[20] = {v[0], v[1], v[2], v[3], v[4], v[5], v[6], north, east, down,
                         v[7], v[8], v[9], v[10], v[11], v[12], eas, lat, lon, alt};
    double sum = 0.0;
    for (int i = 0; i < 20; i++) {
        if (!isfinite(values[i]))
            return NULL;
        sum += values[i];
    }
    if (!isfinite(sum))
        return NULL;
    /* ardupilot_json._STATE_FORMAT, piece by piece */
    static const char *before[20] = {
        "\n{\"timestamp\":", ",\"imu\":{\"gyro\":[", ",", ",", "],\"accel_body\":[", ",", ",",
        "]},\"position\":[", ",", ",", "],\"velocity\":[", ",", ",", "],\"attitude\":[", ",", ",",
        "],\"airspeed\":", ",\"latitude\":", ",\"longitude\":", ",\"altitude\":"};
    static const int precision[20] = {12, 9, 9, 9, 9, 9, 9, 12, 12, 12, 9, 9, 9, 9, 9, 9, 9, 12, 12, 12};
    /* before[0] starts the text; the gyro's opening follows the timestamp */
    char buffer[1024];
    char *out = buffer, *end = buffer + sizeof buffer;
    for (int i = 0; i < 20; i++) {
        if (append_text(&out, end, before[i]) < 0 || append_float(&out, end, values[i], precision[i]) < 0)
            return NULL;
    }
    if (append_text(&out, end, "}\n") < 0)
        return NULL;
    return PyBytes_FromStringAndSize(buffer, out - buffer);
}

static int parse_peer(FramePath *self)
{
    if (self->peer == self->peer_parsed)
        return 0;
    const char *host;
    int port;
    if (!PyArg_ParseTuple(self->peer, "si", &host, &port))
        return -1;
    memset(&self->peer_addr, 0, sizeof self->peer_addr);
    self->peer_addr.sin_family = AF_INET;
    self->peer_addr.sin_port = htons((unsigned short)port);
    if (inet_pton(AF_INET, host, &self->peer_addr.sin_addr) != 1) {
        PyErr_Format(PyExc_ValueError, "peer %s is not an IPv4 address", host);
        return -1;
    }
    Py_INCREF(self->peer);
    Py_XSETREF(self->peer_parsed, self->peer);
    return 0;
}

/* ArduPilotJSON._send: the reply is the last sent whether or not it goes out; 0 sent, -1 not */
static int send_reply(FramePath *self, PyObject *data)
{
    Py_INCREF(data);
    Py_SETREF(self->sent, data);
    self->replied_at = monotonic_s();
    ssize_t n;
    int error;
    Py_BEGIN_ALLOW_THREADS /* as Python's sendto: a thread waiting for the GIL gets it here */
    n = sendto(self->fd, PyBytes_AS_STRING(data), (size_t)PyBytes_GET_SIZE(data), 0,
               (struct sockaddr *)&self->peer_addr, sizeof self->peer_addr);
    error = errno;
    Py_END_ALLOW_THREADS
    if (n < 0) {
        if (!self->send_errno)
            self->send_errno = error;
        return -1;
    }
    self->replies++;
    return 0;
}

/* ArduPilotJSON._send_ahead: the state reached, sent now as the answer to the next frame. 0 done
   (ahead says whether it went), -1 with an exception, 1 the state is not finite (nothing sent,
   *why NOT_FINITE: the Python path refuses it). */
static int send_ahead(FramePath *self, int *why)
{
    PyObject *ready = encode(self);
    if (ready == NULL) {
        if (PyErr_Occurred())
            return -1;
        *why = NOT_FINITE;
        return 1;
    }
    self->ahead = send_reply(self, ready) == 0;
    Py_DECREF(ready);
    return 0;
}

/* The next datagram, as _receive and the quick part of _wait take it. Returns its length, or -1
   with *why set (WAIT: the wait is past the quick part; RECV_ERROR: recv_errno says why). */
static ssize_t receive(FramePath *self, unsigned char *data, size_t size, struct sockaddr_in *sender, int *why)
{
    double waiting_since = -1.0, idle_since = 0.0;
    for (;;) {
        socklen_t len = sizeof *sender;
        ssize_t n;
        int error;
        Py_BEGIN_ALLOW_THREADS /* as Python's recvfrom */
        n = recvfrom(self->fd, data, size, MSG_DONTWAIT, (struct sockaddr *)sender, &len);
        error = errno;
        Py_END_ALLOW_THREADS
        if (n >= 0) {
            double now = monotonic_s();
            if (waiting_since >= 0.0) {
                double silent = now - waiting_since; /* _waited */
                if (silent > self->longest_silence_s)
                    self->longest_silence_s = silent;
                self->idle_s += now - idle_since;
            }
            double turn = now - self->replied_at;
            self->peer_s += turn;
            self->turn_s += (turn - self->turn_s) * self->turn_weight;
            return n;
        }
        if (error != EAGAIN && error != EWOULDBLOCK) {
            self->recv_errno = error;
            *why = RECV_ERROR;
            return -1;
        }
        double now = monotonic_s();
        if (waiting_since < 0.0) { /* ArduPilot's silence runs from our last reply */
            waiting_since = self->replied_at;
            idle_since = now;
        }
        double silent = now - waiting_since;
        if (silent < self->spin_s && self->turn_s < self->spin_s / 2)
            continue;
        if (silent < self->quick_wait_s) {
            struct pollfd p = {self->fd, POLLIN, 0};
            int ms = (int)ceil((self->quick_wait_s - silent) * 1e3); /* select.poll's rounding */
            int ready;
            Py_BEGIN_ALLOW_THREADS /* as Python's poll */
            ready = poll(&p, 1, ms);
            error = errno;
            Py_END_ALLOW_THREADS
            if (ready < 0 && error == EINTR) { /* a signal: Python takes it, and the wait on */
                self->idle_s += monotonic_s() - idle_since;
                *why = WAIT;
                return -1;
            }
            continue;
        }
        self->idle_s += now - idle_since; /* Python's wait goes on from here, with its own clock */
        *why = WAIT;
        return -1;
    }
}

static int set_pending(FramePath *self, const unsigned char *data, ssize_t n, const struct sockaddr_in *sender)
{
    char host[INET_ADDRSTRLEN];
    inet_ntop(AF_INET, &sender->sin_addr, host, sizeof host);
    PyObject *pending = Py_BuildValue("(y#(si))", (const char *)data, (Py_ssize_t)n, host, (int)ntohs(sender->sin_port));
    if (pending == NULL)
        return -1;
    Py_SETREF(self->pending, pending);
    return 0;
}

static inline unsigned read_u16(const unsigned char *p) { return (unsigned)p[0] | ((unsigned)p[1] << 8); }

static int check_bound(FramePath *self)
{
    if (self->readers != NULL && self->run != NULL)
        return 0;
    PyErr_SetString(PyExc_RuntimeError, "FramePath.bind() first: the compiled frames need the flight and the socket");
    return -1;
}

static PyObject *FramePath_advance(FramePath *self, PyObject *arg)
{
    long n = PyLong_AsLong(arg);
    if (n == -1 && PyErr_Occurred())
        return NULL;
    if (check_bound(self) < 0)
        return NULL;
    if (parse_peer(self) < 0)
        return NULL;
    long done = 0;
    int why = DONE;
    unsigned char data[2048]; /* ArduPilotJSON.RECEIVE_BYTES */
    while (done < n) {
        int ahead = self->pipelined && !self->ahead ? send_ahead(self, &why) : 0; /* the answer to the next frame first */
        if (ahead < 0)
            return NULL;
        if (ahead > 0)
            break;
        if (!self->pipelined && self->owed) { /* strict: the reply owed goes first (_reply) */
            PyObject *ready = encode(self);
            if (ready == NULL) {
                if (PyErr_Occurred())
                    return NULL;
                why = NOT_FINITE;
                break;
            }
            self->owed = 0;
            send_reply(self, ready);
            Py_DECREF(ready);
        }
        struct sockaddr_in sender;
        ssize_t len = receive(self, data, sizeof data, &sender, &why);
        if (len < 0)
            break;
        int ordinary = 0;
        int channels = 0;
        if (len == 40 && read_u16(data) == MAGIC_16)
            channels = 16;
        else if (len == 72 && read_u16(data) == MAGIC_32)
            channels = 32;
        if (channels && sender.sin_addr.s_addr == self->peer_addr.sin_addr.s_addr &&
            sender.sin_port == self->peer_addr.sin_port) {
            int rate = (int)read_u16(data + 2);
            long long count = (long long)((unsigned long)data[4] | ((unsigned long)data[5] << 8) |
                                          ((unsigned long)data[6] << 16) | ((unsigned long)data[7] << 24));
            double due = self->due + 1.0; /* FrameClock.advance at a rate of one step a frame */
            long long steps = (long long)floor(due + 0.5) - self->made;
            if (rate == self->rate && count == self->last_count + 1 && steps == 1) {
                ordinary = 1;
                if (self->pipelined && !self->ahead) { /* its answer could not go ahead of it: now (_frame_ahead) */
                    PyObject *ready = encode(self);
                    if (ready == NULL && PyErr_Occurred())
                        return NULL;
                    if (ready != NULL) { /* unchanged since it was sent ahead, and finite then */
                        send_reply(self, ready);
                        Py_DECREF(ready);
                    }
                }
                self->ahead = 0;
                self->last_count = count; /* _take */
                self->frames++;
                for (Py_ssize_t i = 0; i < self->n_servos; i++) {
                    int ch = self->channel[i];
                    unsigned raw = ch <= channels ? read_u16(data + 8 + 2 * (ch - 1)) : 0;
                    if (raw) { /* 0: an output ArduPilot does not drive leaves the property */
                        double x = (double)raw * self->scale[i] + self->offset[i];
                        x = x < self->low[i] ? self->low[i] : x > self->high[i] ? self->high[i] : x;
                        PyObject *value = PyFloat_FromDouble(x);
                        if (value == NULL)
                            return NULL;
                        PyObject *r = PyObject_CallOneArg(self->setters[i], value);
                        Py_DECREF(value);
                        if (r == NULL)
                            return NULL;
                        Py_DECREF(r);
                    }
                }
                self->due = due;
                self->made += 1;
                if (!self->pipelined)
                    self->owed = 1;
                done++;
                double stepped_at = monotonic_s();
                PyObject *r = PyObject_CallNoArgs(self->run); /* the frame's one FDM step */
                self->step_s += monotonic_s() - stepped_at;
                if (r == NULL)
                    return NULL;
                int more = PyObject_IsTrue(r);
                Py_DECREF(r);
                if (more < 0)
                    return NULL;
                if (!more) {
                    why = ENDED;
                    break;
                }
                ahead = self->pipelined ? send_ahead(self, &why) : 0; /* the state reached, ahead of the next frame */
                if (ahead < 0)
                    return NULL;
                if (ahead > 0)
                    break;
            }
        }
        if (!ordinary) {
            if (set_pending(self, data, len, &sender) < 0)
                return NULL;
            why = PENDING;
            break;
        }
    }
    return PyLong_FromLong(why);
}

/* FramePath(): the lockstep's state before the first frame (ArduPilotJSON's, both paths'). */
static int FramePath_init(FramePath *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "", kwlist))
        return -1;
    self->last_count = -1;
    PyObject *empty = PyBytes_FromStringAndSize(NULL, 0);
    if (empty == NULL)
        return -1;
    Py_XSETREF(self->sent, empty);
    Py_INCREF(Py_None);
    Py_XSETREF(self->peer, Py_None);
    Py_INCREF(Py_None);
    Py_XSETREF(self->pending, Py_None);
    return 0;
}

/* bind(fd, pipelined, readers, servos, run, spin_s, quick_wait_s, turn_weight): what the compiled
   frames need of the flight and the socket, once the flight is known (ArduPilotJSON.start). */
static PyObject *FramePath_bind(FramePath *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"fd", "pipelined", "readers", "servos", "run", "spin_s", "quick_wait_s", "turn_weight", NULL};
    int fd, pipelined;
    PyObject *readers, *servos, *run;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "ipO!O!Oddd", kwlist, &fd, &pipelined, &PyTuple_Type, &readers,
                                     &PyTuple_Type, &servos, &run, &self->spin_s, &self->quick_wait_s, &self->turn_weight))
        return NULL;
    if (PyTuple_GET_SIZE(readers) != N_READS) {
        PyErr_Format(PyExc_ValueError, "%d (read, factor) pairs wanted", N_READS);
        return NULL;
    }
    if (PyTuple_GET_SIZE(servos) > MAX_SERVOS) {
        PyErr_Format(PyExc_ValueError, "at most %d servo inputs", MAX_SERVOS);
        return NULL;
    }
    PyObject *calls = PyTuple_New(N_READS);
    if (calls == NULL)
        return NULL;
    for (int i = 0; i < N_READS; i++) {
        PyObject *read;
        double factor;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(readers, i), "Od", &read, &factor)) {
            Py_DECREF(calls);
            return NULL;
        }
        Py_INCREF(read);
        PyTuple_SET_ITEM(calls, i, read);
        self->factors[i] = factor;
    }
    Py_XSETREF(self->readers, calls);
    for (Py_ssize_t i = 0; i < self->n_servos; i++)
        Py_CLEAR(self->setters[i]);
    self->n_servos = 0;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(servos); i++) {
        PyObject *set;
        int channel;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(servos, i), "iddddO", &channel, &self->scale[i], &self->offset[i],
                              &self->low[i], &self->high[i], &set))
            return NULL;
        if (channel < 1) {
            PyErr_Format(PyExc_ValueError, "servo channel %d: channels count from 1", channel);
            return NULL;
        }
        self->channel[i] = channel;
        Py_INCREF(set);
        self->setters[i] = set;
        self->n_servos = i + 1;
    }
    Py_INCREF(run);
    Py_XSETREF(self->run, run);
    self->fd = fd;
    self->pipelined = pipelined;
    Py_RETURN_NONE;
}

static int FramePath_traverse(FramePath *self, visitproc visit, void *arg)
{
    Py_VISIT(self->readers);
    for (Py_ssize_t i = 0; i < self->n_servos; i++)
        Py_VISIT(self->setters[i]);
    Py_VISIT(self->run);
    Py_VISIT(self->sent);
    Py_VISIT(self->peer);
    Py_VISIT(self->peer_parsed);
    Py_VISIT(self->pending);
    return 0;
}

static int FramePath_clear(FramePath *self)
{
    Py_CLEAR(self->readers);
    for (Py_ssize_t i = 0; i < self->n_servos; i++)
        Py_CLEAR(self->setters[i]);
    self->n_servos = 0;
    Py_CLEAR(self->run);
    Py_CLEAR(self->sent);
    Py_CLEAR(self->peer);
    Py_CLEAR(self->peer_parsed);
    Py_CLEAR(self->pending);
    return 0;
}

static void FramePath_dealloc(FramePath *self)
{
    PyObject_GC_UnTrack(self);
    FramePath_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

#define MEMBER(name, type) {#name, type, offsetof(FramePath, name), 0, NULL}
static PyMemberDef FramePath_members[] = {
    MEMBER(origin_lat, T_DOUBLE), MEMBER(origin_lon, T_DOUBLE), MEMBER(origin_alt, T_DOUBLE),
    MEMBER(last_count, T_LONGLONG), MEMBER(rate, T_INT), MEMBER(owed, T_INT), MEMBER(ahead, T_INT),
    MEMBER(due, T_DOUBLE), MEMBER(made, T_LONGLONG),
    MEMBER(turn_s, T_DOUBLE), MEMBER(replied_at, T_DOUBLE), MEMBER(peer_s, T_DOUBLE), MEMBER(idle_s, T_DOUBLE),
    MEMBER(longest_silence_s, T_DOUBLE), MEMBER(step_s, T_DOUBLE), MEMBER(frames, T_LONGLONG), MEMBER(replies, T_LONGLONG),
    MEMBER(sent, T_OBJECT_EX), MEMBER(peer, T_OBJECT_EX), MEMBER(pending, T_OBJECT_EX),
    MEMBER(send_errno, T_INT), MEMBER(recv_errno, T_INT),
    {NULL}};

static PyObject *FramePath_encode(FramePath *self, PyObject *Py_UNUSED(ignored))
{
    if (check_bound(self) < 0)
        return NULL;
    PyObject *r = encode(self);
    if (r == NULL && !PyErr_Occurred())
        Py_RETURN_NONE;
    return r;
}

static PyMethodDef FramePath_methods[] = {
    {"advance", (PyCFunction)FramePath_advance, METH_O,
     "advance(n) -> why: up to n ordinary frames, each answered and stepped (the member frames counts them); why: "
     "0 all made, 1 the flight ended (run() False), 2 a datagram is pending, 3 a longer wait, "
     "4 receiving failed (recv_errno), 5 the state is not finite"},
    {"bind", (PyCFunction)(void (*)(void))FramePath_bind, METH_VARARGS | METH_KEYWORDS,
     "bind(fd, pipelined, readers, servos, run, spin_s, quick_wait_s, turn_weight): the flight and the socket the "
     "compiled frames use"},
    {"encode", (PyCFunction)FramePath_encode, METH_NOARGS, "StateEncoder.encode's bytes, or None when the state is not finite"},
    {NULL}};

static PyTypeObject FramePathType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "jsbnav.autopilots._lockstep.FramePath",
    .tp_doc = "The JSON lockstep's state, and its ordinary frames once bound (module docstring).",
    .tp_basicsize = sizeof(FramePath),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)FramePath_init,
    .tp_dealloc = (destructor)FramePath_dealloc,
    .tp_traverse = (traverseproc)FramePath_traverse,
    .tp_clear = (inquiry)FramePath_clear,
    .tp_members = FramePath_members,
    .tp_methods = FramePath_methods,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_lockstep",
                                    "The JSON lockstep's ordinary frames, compiled (see _lockstep.c).", -1, NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__lockstep(void)
{
    if (PyType_Ready(&FramePathType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&FramePathType);
    if (PyModule_AddObject(m, "FramePath", (PyObject *)&FramePathType) < 0) {
        Py_DECREF(&FramePathType);
        Py_DECREF(m);
        return NULL;
    }
    PyModule_AddIntConstant(m, "DONE", DONE);
    PyModule_AddIntConstant(m, "ENDED", ENDED);
    PyModule_AddIntConstant(m, "PENDING", PENDING);
    PyModule_AddIntConstant(m, "WAIT", WAIT);
    PyModule_AddIntConstant(m, "RECV_ERROR", RECV_ERROR);
    PyModule_AddIntConstant(m, "NOT_FINITE", NOT_FINITE);
    return m;
}
