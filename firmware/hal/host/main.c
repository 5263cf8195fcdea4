/* node-host: the node firmware on a POSIX host. The serial side is a TCP port (one gateway at a
 * time, pyserial URL socket://host:port) or a pty; the DW1000 is the register-level model, and
 * what its receiver hears comes from a simulated recording (air.h).
 *
 *   node-host --node-id 4 --recording rec.pccrec [--port 0] [--host 127.0.0.1] [--pty]
 *             [--role transceiver|receiver] [--eui64 HEX] [--seconds S]
 *
 * It prints `node N: socket://HOST:PORT` (or `node N: /dev/pts/K`) once it listens, as
 * `pcc emulate` does, and exits 3 at the first transaction the model finds the user manual does
 * not allow. */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "air.h"
#include "board.h"
#include "board_host.h"
#include "dw1000_model.h"
#include "node.h"
#include "recording.h"

#define EXIT_VIOLATION 3
#define READ_CHUNK 4096
/* What the model's SAR reads: 3.3 V and 23.5 degC, against OTP calibration bytes of a typical
 * part (the Python emulator reports 23.5 - 24.0 degC and 3.3 V). */
#define HOST_SUPPLY_MV 3300
#define HOST_TEMPERATURE_CDEG 2350
#define HOST_OTP_VBAT 0xA4
#define HOST_OTP_TEMP 0x80

static volatile sig_atomic_t stop_signal;

static void on_signal(int sig)
{
    stop_signal = sig;
}

static struct node node; /* 21 KB: static, as on the board */

struct options {
    int node_id;
    const char *recording;
    const char *host;
    int port;
    int pty;
    int role; /* -1: from the recording */
    uint64_t eui64;
    int have_eui;
    double seconds;
};

static void usage(void)
{
    fprintf(stderr, "usage: node-host --node-id N --recording FILE [--port P] [--host ADDR] [--pty]\n"
                    "                 [--role transceiver|receiver] [--eui64 HEX] [--seconds S]\n");
    exit(2);
}

static void parse(int argc, char **argv, struct options *o)
{
    static const struct option longs[] = {
        {"node-id", required_argument, 0, 'n'}, {"recording", required_argument, 0, 'r'},
        {"host", required_argument, 0, 'h'},    {"port", required_argument, 0, 'p'},
        {"pty", no_argument, 0, 't'},           {"role", required_argument, 0, 'o'},
        {"eui64", required_argument, 0, 'e'},   {"seconds", required_argument, 0, 's'},
        {0, 0, 0, 0},
    };
    *o = (struct options){.node_id = -1, .host = "127.0.0.1", .role = -1};
    int c;
    while ((c = getopt_long(argc, argv, "", longs, NULL)) != -1) {
        switch (c) {
        case 'n': o->node_id = atoi(optarg); break;
        case 'r': o->recording = optarg; break;
        case 'h': o->host = optarg; break;
        case 'p': o->port = atoi(optarg); break;
        case 't': o->pty = 1; break;
        case 'o':
            if (strcmp(optarg, "transceiver") == 0) {
                o->role = PCC_ROLE_TRANSCEIVER;
            } else if (strcmp(optarg, "receiver") == 0) {
                o->role = PCC_ROLE_RECEIVER;
            } else {
                usage();
            }
            break;
        case 'e': o->eui64 = strtoull(optarg, NULL, 16); o->have_eui = 1; break;
        case 's': o->seconds = atof(optarg); break;
        default: usage();
        }
    }
    if (o->node_id < 0 || o->node_id > 254 || !o->recording || o->port < 0 || o->port > 65535) {
        usage();
    }
}

static int listen_tcp(const struct options *o, int *port)
{
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    int one = 1;
    setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons((uint16_t)o->port)};
    if (inet_pton(AF_INET, o->host, &a.sin_addr) != 1 || bind(fd, (struct sockaddr *)&a, sizeof a) != 0 ||
        listen(fd, 1) != 0) {
        fprintf(stderr, "node-host: cannot listen on %s:%d: %s\n", o->host, o->port, strerror(errno));
        exit(1);
    }
    socklen_t len = sizeof a;
    getsockname(fd, (struct sockaddr *)&a, &len);
    *port = ntohs(a.sin_port);
    return fd;
}

static int open_pty(char *name, size_t name_len, int *slave)
{
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0 || grantpt(m) != 0 || unlockpt(m) != 0 || ptsname_r(m, name, name_len) != 0) {
        fprintf(stderr, "node-host: cannot open a pty: %s\n", strerror(errno));
        exit(1);
    }
    /* hold the slave open ourselves: the master never sees a hang-up between gateway sessions */
    *slave = open(name, O_RDWR | O_NOCTTY);
    struct termios t;
    tcgetattr(*slave, &t);
    cfmakeraw(&t);
    tcsetattr(*slave, TCSANOW, &t);
    fcntl(m, F_SETFL, O_NONBLOCK);
    return m;
}

static void check_model(void)
{
    if (dwm_violations()) {
        fprintf(stderr, "node-host: the DW1000 model refused a transaction: %s (%u in all)\n", dwm_first_violation(),
                dwm_violations());
        exit(EXIT_VIOLATION);
    }
}

/* Write what the node queued; returns whether bytes are still waiting (the socket is full). */
static int flush_output(int fd)
{
    for (;;) {
        const uint8_t *p;
        uint16_t n = node_tx_peek(&node, &p);
        if (!n) {
            return 0;
        }
        ssize_t w = write(fd, p, n);
        if (w <= 0) {
            return 1;
        }
        node_tx_done(&node, (uint16_t)w);
    }
}

static void discard_output(void)
{
    const uint8_t *p;
    uint16_t n;
    while ((n = node_tx_peek(&node, &p)) != 0) {
        node_tx_done(&node, n);
    }
}

int main(int argc, char **argv)
{
    struct options o;
    parse(argc, argv, &o);
    static struct recording rec;
    char err[256];
    if (recording_open(&rec, o.recording, err, sizeof err) != 0) {
        fprintf(stderr, "node-host: %s\n", err);
        return 1;
    }
    int role = o.role;
    for (unsigned i = 0; role < 0 && i < rec.n_nodes; i++) {
        if (rec.node_id[i] == o.node_id) {
            role = rec.node_role[i];
        }
    }
    if (role < 0) {
        role = PCC_ROLE_TRANSCEIVER;
    }
    struct dwm_options mo = {
        .now_ns = board_host_now_ns,
        .eui64 = o.have_eui ? o.eui64 : (0x00DECA0000000000ull | (uint64_t)o.node_id),
        .otp_vbat_3v3 = HOST_OTP_VBAT, .otp_temp_23c = HOST_OTP_TEMP,
        .supply_mv = HOST_SUPPLY_MV, .temperature_cdeg = HOST_TEMPERATURE_CDEG,
        .air = air_from_recording, .air_ctx = &rec,
    };
    dwm_init(&mo);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);

    int listener = -1, client = -1, slave = -1, port = 0;
    char where[128];
    if (o.pty) {
        char name[64];
        client = open_pty(name, sizeof name, &slave);
        snprintf(where, sizeof where, "%s", name);
    } else {
        listener = listen_tcp(&o, &port);
        snprintf(where, sizeof where, "socket://%s:%d", o.host, port);
    }
    node_init(&node, (uint8_t)o.node_id, (uint8_t)role, board_now_us());
    check_model();
    printf("node %d: %s\n", o.node_id, where);
    fflush(stdout);
    fprintf(stderr, "node-host: node %d (%s) on %s, recording %s: %u superframes, %u links, %u taps\n", o.node_id,
            role == PCC_ROLE_RECEIVER ? "receiver" : "transceiver", where, o.recording, (unsigned)rec.n_frames,
            (unsigned)rec.n_links, (unsigned)rec.n_taps);

    uint64_t t_end = o.seconds > 0 ? board_host_now_ns() + (uint64_t)(o.seconds * 1e9) : 0;
    uint8_t buf[READ_CHUNK];
    int blocked = 0;
    while (!stop_signal && (!t_end || board_host_now_ns() < t_end)) {
        uint32_t now = board_now_us();
        node_poll(&node, now);
        check_model();
        if (client >= 0) {
            blocked = flush_output(client);
        } else {
            discard_output();
        }
        /* sleep until the node's next timed work, the model's next event, or input */
        uint64_t wait_ns = (uint64_t)node_idle_us(&node, board_now_us()) * 1000u;
        uint64_t event = dwm_next_event_ns(), t = board_host_now_ns();
        if (event) {
            uint64_t until = event > t ? event - t : 0;
            wait_ns = until < wait_ns ? until : wait_ns;
        }
        struct pollfd fds[2];
        nfds_t nfds = 0;
        if (listener >= 0) {
            fds[nfds++] = (struct pollfd){.fd = listener, .events = POLLIN};
        }
        if (client >= 0) {
            fds[nfds++] = (struct pollfd){.fd = client, .events = (short)(POLLIN | (blocked ? POLLOUT : 0))};
        }
        struct timespec ts = {.tv_sec = (time_t)(wait_ns / 1000000000u), .tv_nsec = (long)(wait_ns % 1000000000u)};
        if (ppoll(fds, nfds, &ts, NULL) <= 0) {
            continue;
        }
        for (nfds_t i = 0; i < nfds; i++) {
            if (fds[i].fd == listener && (fds[i].revents & POLLIN)) {
                int c = accept4(listener, NULL, NULL, SOCK_NONBLOCK | SOCK_CLOEXEC);
                if (c < 0) {
                    continue;
                }
                if (client >= 0) { /* one gateway at a time: a second is closed at once */
                    close(c);
                    continue;
                }
                int one = 1;
                setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
                client = c;
                node_reset(&node, board_now_us()); /* a new connection: the node boots (3.2) */
            } else if (fds[i].fd == client && (fds[i].revents & (POLLIN | POLLHUP | POLLERR))) {
                ssize_t n = read(client, buf, sizeof buf);
                if (n > 0) {
                    node_rx(&node, buf, (size_t)n, board_now_us());
                } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
                    if (o.pty) {
                        continue; /* the pty stays; the gateway may open it again */
                    }
                    close(client); /* the connection is gone: back to IDLE (3.2) */
                    client = -1;
                    node_reset(&node, board_now_us());
                }
            }
        }
    }
    const struct node_counters *c = &node.counters;
    fprintf(stderr, "node-host: node %d stopped: %u SYNCs, %u reports, %u frames sent, %u received, %u rx errors, "
                    "%u late slots, %u overruns\n", o.node_id, c->sync_count, c->report_count, c->tx_count, c->rx_count,
            c->rx_error_count, c->late_slots, c->overrun_count);
    if (slave >= 0) {
        close(slave);
    }
    return 0;
}
