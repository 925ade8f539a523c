"""Tests of the SMT-BD1 link (CommandScheduler, SerialLink) against the emulator on a pty.

References: appendix B's command files, 9600 bit/s 8N1 wire time and the ``:`` prompt of
section 3.1.
"""

import threading
import time

import pytest

from eha_amplifier.emulator import AmplifierMode, PtyServer, SMTBD1Config, SMTBD1Emulator
from eha_amplifier.link import (
    CommandScheduler,
    LinkConfig,
    LinkFault,
    LinkFaultError,
    PortBusyError,
    PortMissingError,
    SchedulerConfig,
    SchedulerState,
    SerialLink,
)

BYTE = 10 / 9600  # 8N1 at 9600 bit/s
STOP = [b'CV0000\r', b'SS\r', b'AR\r', b'SS\r']  # mdlTerminate's 0 rpm, then stop.txt
# Appendix B initiate.txt read columnwise, then manual.txt.
INITIATE = (
    'AD0000 AD ID ME SS NP PM CL AF FC BP KP KI FI KE KV IN IM TL VL RC ZN ZP ZW VE HW SS '
    'MS MA MS1 MS SS VL TL SS IM IN RC SS SS ER SS AR SS'
).split()
MANUAL = ['SS', 'MS', 'DI', 'MA', 'SS']


def scheduler(**kwargs):
    return CommandScheduler(SchedulerConfig(**kwargs), STOP)


# --- CommandScheduler in virtual time -------------------------------------------------


def test_first_demand_goes_out_at_once():
    s = scheduler()
    assert s.poll(0.0) is None
    s.offer(0x0052, 0.0)
    assert s.poll(0.0) == b'CV0052\r'


def test_a_safety_stop_overtakes_the_frame_in_flight_and_the_pacing_holds():
    s = scheduler(watchdog_time=None)
    s.offer(0x0333, 0.0)
    assert s.poll(0.0) == b'CV0333\r'
    s.offer(0x0334, 1e-3)
    assert s.poll(1e-3) is None  # a demand waits for the prompt
    s.offer_stop(2e-3)
    assert s.poll(2e-3) == b'CV0000\r'  # a stop does not: 7.3 ms on the wire saved
    s.offer_stop(3e-3)
    assert s.poll(3e-3) is None  # 0 rpm is already on its way: paced again
    s.on_bytes(b':', 9.4e-3)  # CV0333's prompt, owed: CV0000 is still in flight
    assert s.in_flight == b'CV0000\r'
    assert s.poll(9.4e-3) is None
    s.on_bytes(b':', 16.7e-3)  # CV0000's prompt
    assert s.in_flight is None
    assert s.poll(16.7e-3) == b'CV0000\r'  # the stop offered at 3 ms, after its prompt
    stats = s.stats()
    assert (stats.prompts, stats.stray_prompts, stats.speed_frames) == (2, 0, 3)


def test_a_safety_stop_with_0_rpm_on_the_wire_waits_for_the_prompt():
    s = scheduler(watchdog_time=None)
    s.offer(0, 0.0)
    assert s.poll(0.0) == b'CV0000\r'
    s.offer_stop(1e-3)
    assert s.poll(1e-3) is None
    s.on_bytes(b':', 8.4e-3)
    assert s.poll(8.4e-3) == b'CV0000\r'


def test_one_in_flight_and_newest_demand_wins():
    s = scheduler()
    s.offer(0x0001, 0.0)
    assert s.poll(0.0) == b'CV0001\r'
    for i in range(2, 7):
        s.offer(i, i * 1e-3)
        assert s.poll(i * 1e-3) is None
    s.on_bytes(b':', 8.4e-3)
    assert s.poll(8.4e-3) == b'CV0006\r'
    assert s.poll(8.5e-3) is None
    s.on_bytes(b':', 17e-3)
    assert s.poll(17e-3) is None  # nothing new offered: nothing resent
    stats = s.stats()
    assert stats.superseded == 4
    assert stats.speed_frames == 2
    assert stats.prompts == 2


def test_commands_go_before_demands_one_per_prompt():
    s = scheduler(watchdog_time=None)
    s.queue_commands([b'AD0000\r', b'SS\r'])
    s.offer(0x0333, 0.0)
    assert s.poll(0.0) == b'AD0000\r'
    assert s.poll(0.001) is None
    s.on_bytes(b':', 0.01)
    assert s.poll(0.01) == b'SS\r'
    s.on_bytes(b':', 0.02)
    assert s.poll(0.02) == b'CV0333\r'
    assert s.stats().command_frames == 2


def test_timeout_resends_newest_then_faults_and_stops():
    s = scheduler(prompt_timeout=0.05, max_retries=2, watchdog_time=None)
    s.offer(0x0052, 0.0)
    assert s.poll(0.0) == b'CV0052\r'
    assert s.poll(0.049) is None
    assert s.next_deadline() == pytest.approx(0.05)
    assert s.poll(0.05) == b'CV0052\r'
    s.offer(0x0333, 0.06)
    assert s.poll(0.1) == b'CV0333\r'
    assert s.fault is None
    assert s.poll(0.151) == b'CV0000\r'
    assert s.fault is LinkFault.NO_PROMPT
    assert s.state is SchedulerState.STOPPING
    s.offer(0x0052, 0.16)  # ignored once faulted
    # The device does not answer: the stop frames go out at once, unpaced.
    assert [s.poll(0.151) for _ in STOP[1:]] == STOP[1:]
    assert s.poll(0.151) is None
    assert s.state is SchedulerState.STOPPED
    assert not s.stop_acknowledged
    stats = s.stats()
    assert stats.timeouts == 3
    assert stats.frames == 3 + len(STOP)


def test_a_stop_without_prompt_sends_the_rest_unpaced_within_one_prompt_timeout():
    # A device frozen while a demand is in flight: the stop costs the frame in flight's
    # timeout and then nothing more.
    s = scheduler(prompt_timeout=0.5, watchdog_time=None)
    s.offer(0x0333, 0.0)
    assert s.poll(0.0) == b'CV0333\r'
    s.stop(STOP)
    assert s.poll(0.499) is None
    assert [s.poll(0.5) for _ in STOP] == STOP
    assert s.poll(0.5) is None
    assert (s.state, s.stop_acknowledged) == (SchedulerState.STOPPED, False)
    assert s.stats().timeouts == 1


def test_an_answered_stop_is_acknowledged_frame_by_frame():
    s = scheduler(prompt_timeout=0.5, watchdog_time=None)
    s.stop(STOP)
    for k, frame in enumerate(STOP):
        assert s.poll(0.01 * k) == frame
        assert s.poll(0.01 * k) is None  # paced: one in flight
        s.on_bytes(b':', 0.01 * k + 0.005)
    assert s.poll(1.0) is None
    assert (s.state, s.stop_acknowledged) == (SchedulerState.STOPPED, True)


def test_command_retry_resends_same_command():
    s = scheduler(prompt_timeout=0.05, max_retries=1)
    s.queue_commands([b'AD0000\r'])
    assert s.poll(0.0) == b'AD0000\r'
    assert s.poll(0.05) == b'AD0000\r'
    s.on_bytes(b':', 0.06)
    assert s.idle
    assert s.fault is None


def test_watchdog_sends_zero_once():
    s = scheduler(watchdog_time=0.02)
    s.offer(0x0333, 0.0)
    assert s.poll(0.0) == b'CV0333\r'
    s.on_bytes(b':', 0.0094)
    assert s.poll(0.01) is None
    assert s.next_deadline() == pytest.approx(0.02)
    assert s.poll(0.02) == b'CV0000\r'
    s.on_bytes(b':', 0.03)
    assert s.poll(0.5) is None
    assert s.stats().watchdog_trips == 1


def test_fresh_demands_keep_watchdog_quiet():
    s = scheduler(watchdog_time=0.02)
    sent = []
    for k in range(100):
        t = k * 1e-3
        s.offer(0x0100 + k, t)
        frame = s.poll(t)
        if frame:
            sent.append(frame)
            s.on_bytes(b':', t + 0.0005)
    assert b'CV0000\r' not in sent
    assert s.stats().watchdog_trips == 0


def test_garbage_faults_and_stops_at_once_unpaced():
    # A garbled device may never prompt: the stop frames do not wait for the frame in flight.
    s = scheduler(prompt_timeout=0.05)
    s.offer(0x0333, 0.0)
    assert s.poll(0.0) == b'CV0333\r'
    s.on_bytes(b'\x00\xfe', 0.001)
    assert s.fault is LinkFault.GARBAGE
    assert [s.poll(0.001) for _ in STOP] == STOP
    assert s.poll(0.001) is None
    s.on_bytes(b'\xff:', 0.002)
    assert s.poll(0.1) is None
    assert (s.state, s.stop_acknowledged) == (SchedulerState.STOPPED, False)
    stats = s.stats()
    assert (stats.garbage_bytes, stats.timeouts, stats.frames) == (3, 0, 1 + len(STOP))


def test_rejection_counts_error_stray_prompt_and_flow_bytes_are_ignored():
    s = scheduler()
    s.offer(0x0001, 0.0)
    s.poll(0.0)
    s.on_bytes(b'?\r\n\x13\x11:', 0.01)
    s.on_bytes(b':', 0.02)
    stats = s.stats()
    assert stats.errors == 1
    assert stats.stray_prompts == 1
    assert stats.garbage_bytes == 0
    assert s.fault is None


def test_latency_is_offer_to_write():
    s = scheduler(watchdog_time=None)
    s.offer(0x0001, 0.0)
    s.poll(0.0)
    s.offer(0x0002, 0.004)
    s.on_bytes(b':', 0.007)
    assert s.poll(0.007) == b'CV0002\r'
    stats = s.stats()
    assert stats.latencies == pytest.approx((0.0, 0.003))
    assert stats.latency_p50 == pytest.approx(0.0015)


def test_config_errors():
    with pytest.raises(ValueError, match='prompt_timeout'):
        SchedulerConfig(prompt_timeout=0.0)
    with pytest.raises(ValueError, match='max_retries'):
        SchedulerConfig(max_retries=-1)
    with pytest.raises(ValueError, match='watchdog_time'):
        SchedulerConfig(watchdog_time=0.0)
    with pytest.raises(ValueError, match='speed word'):
        CommandScheduler().offer(0x10000, 0.0)
    with pytest.raises(ValueError, match='port'):
        LinkConfig('')
    with pytest.raises(ValueError, match='command file name'):
        SerialLink(LinkConfig('/dev/ttyS0', init_sequence=('fast',)))


def cosimulate(processing_time, sample_time, duration=2.0, step=5e-5):
    """Run scheduler and emulator in virtual time; demands change every millisecond.

    sample_time=None polls at every step (event driven); otherwise the scheduler sees
    the line only at each sample, as the thesis's 1 kHz S-function does: mdlOutputs
    first sends (if the previous sample saw ':'), then reads (GetComm).
    """
    s = scheduler(watchdog_time=None)
    emulator = SMTBD1Emulator(SMTBD1Config(processing_time=processing_time))
    emulator.receive(b'SS\rMS\rDI\rMA\rSS\r', 0.0)
    emulator.pending_output(1.0)
    setup_overruns = emulator.overruns  # the file above was sent without waiting
    every = 1 if sample_time is None else round(sample_time / step)
    for k in range(round(duration / step)):
        t = 1.0 + k * step
        if k % round(1e-3 / step) == 0:
            s.offer(0x0100 + k % 0x100, t)
        if k % every == 0:
            frame = s.poll(t)
            if frame:
                emulator.receive(frame, t)
            s.on_bytes(emulator.pending_output(t), t)
    return s.stats(), emulator.overruns - setup_overruns


def test_rate_is_bounded_by_9600_baud():
    stats, overruns = cosimulate(processing_time=0.0, sample_time=None)
    wire_limit = 1 / (8 * BYTE)  # 7-byte frame + 1-byte prompt: 120 Hz
    assert stats.command_rate_hz <= wire_limit
    assert stats.command_rate_hz > 0.97 * wire_limit
    assert overruns == 0
    assert stats.timeouts == 0


def test_thesis_driver_timing_gives_about_90_hz():
    # 1 kHz sampling and ~1 ms amplifier processing: section 3.1's "approximately 90 Hz".
    stats, overruns = cosimulate(processing_time=1e-3, sample_time=1e-3)
    assert 85.0 < stats.command_rate_hz < 95.0
    assert overruns == 0


# --- SerialLink over a real pty against the emulator ---------------------------------


@pytest.fixture
def server():
    pty_server = PtyServer(SMTBD1Emulator())
    yield pty_server
    pty_server.close()


def texts(emulator):
    return [c.text for c in emulator.commands]


def wait_for(predicate, timeout=1.0):
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(0.002)
    return True


def no_watchdog(**kwargs):
    return SchedulerConfig(watchdog_time=None, **kwargs)


def test_init_sequence_recorded_command_by_command(server):
    with SerialLink(LinkConfig(server.path)) as link:
        assert texts(server.emulator) == INITIATE + MANUAL
        assert all(c.accepted for c in server.emulator.commands)
        assert server.emulator.mode is AmplifierMode.MANUAL
        assert server.emulator.overruns == 0
        assert link.stats().prompts == 49


def test_frames_byte_for_byte_and_close_sends_stop(server):
    emulator = server.emulator
    config = LinkConfig(server.path, scheduler=no_watchdog(), init_sequence=('manual',))
    with SerialLink(config) as link:
        for word, rpm in ((0x0052, 82), (0x0333, 819), (0xFCCC, -820)):
            link.set_demand(word)
            assert wait_for(lambda r=rpm: server.speed_rpm() == pytest.approx(r * 4000 / 32767))
    assert bytes(emulator.received) == (
        b'SS\rMS\rDI\rMA\rSS\r' + b'CV0052\rCV0333\rCVFCCC\r' + b''.join(STOP)
    )
    assert not emulator.enabled
    assert not link.is_open


def test_close_with_disconnect(server):
    config = LinkConfig(server.path, init_sequence=('manual',), disconnect_at_close=True)
    link = SerialLink(config)
    link.open()
    link.set_demand(0x0333)
    assert link.close()  # every stop frame acknowledged
    assert link.close()  # closed: nothing more to acknowledge
    assert texts(server.emulator)[-7:] == ['CV0000', 'SS', 'AR', 'SS', 'MS', 'SS', 'MS0']
    assert server.emulator.mode is AmplifierMode.DISCONNECTED


def test_prompt_flow_control_at_1khz(server):
    config = LinkConfig(server.path, init_sequence=('manual',))
    with SerialLink(config) as link:
        start = time.monotonic()
        before = len(server.emulator.commands)
        k = 0
        while time.monotonic() - start < 0.3:
            link.set_demand(0x0100 + k % 256)
            k += 1
            time.sleep(0.001)
        elapsed = time.monotonic() - start
        frames = len(server.emulator.commands) - before
        stats = link.stats()
    assert server.emulator.overruns == 0
    assert frames <= elapsed / (8 * BYTE) + 2  # cannot beat the 9600-baud wire
    assert frames >= 10
    assert stats.superseded > 0
    assert stats.timeouts == 0


def test_watchdog_sends_cv0000(server):
    config = LinkConfig(server.path, init_sequence=('manual',))
    with SerialLink(config) as link:
        link.set_demand(0x0333)
        assert wait_for(lambda: server.emulator.speed_word == 0x0333)
        assert wait_for(lambda: link.stats().watchdog_trips == 1)
        assert wait_for(lambda: texts(server.emulator)[-1] == 'CV0000')
        assert wait_for(lambda: server.speed_rpm() == 0.0)


def test_missing_port(tmp_path):
    with pytest.raises(PortMissingError, match='does not exist'):
        SerialLink(LinkConfig(str(tmp_path / 'ttyS99'))).open()


def test_busy_port(server):
    with SerialLink(LinkConfig(server.path, init_sequence=('manual',))):
        with pytest.raises(PortBusyError, match='in use'):
            SerialLink(LinkConfig(server.path, init_sequence=())).open()


class FaultRecorder:
    def __init__(self):
        self.faults = []
        self.event = threading.Event()

    def __call__(self, fault):
        self.faults.append(fault)
        self.event.set()


def test_no_prompt_fault(server):
    recorder = FaultRecorder()
    config = LinkConfig(
        server.path,
        init_sequence=('manual',),
        scheduler=no_watchdog(prompt_timeout=0.03, max_retries=1),
    )
    link = SerialLink(config, on_fault=recorder)
    link.open()
    mark = len(server.emulator.received)
    server.emulator.silent = True
    link.set_demand(0x0333)
    assert recorder.event.wait(1.0)
    assert recorder.faults == [LinkFault.NO_PROMPT]
    with pytest.raises(LinkFaultError):
        link.set_demand(0x0052)
    assert wait_for(lambda: server.emulator.received.endswith(b''.join(STOP)))
    assert not link.close()  # the stop frames were not acknowledged
    assert bytes(server.emulator.received[mark:]) == b'CV0333\r' * 2 + b''.join(STOP)
    assert link.stats().timeouts == 2
    assert recorder.faults == [LinkFault.NO_PROMPT]


def test_no_prompt_during_init_raises():
    with PtyServer(SMTBD1Emulator()) as pty_server:
        pty_server.emulator.silent = True
        config = LinkConfig(
            pty_server.path, init_sequence=('manual',), scheduler=no_watchdog(prompt_timeout=0.02)
        )
        link = SerialLink(config)
        with pytest.raises(LinkFaultError, match='no_prompt'):
            link.open()
        assert not link.is_open


def test_disconnect_mid_run():
    recorder = FaultRecorder()
    pty_server = PtyServer(SMTBD1Emulator())
    link = SerialLink(LinkConfig(pty_server.path, init_sequence=('manual',)), on_fault=recorder)
    link.open()
    link.set_demand(0x0333)
    pty_server.close()
    assert recorder.event.wait(1.0)
    assert recorder.faults == [LinkFault.DISCONNECT]
    link.close()
    assert not link.is_open


def test_garbage_fault_stops_motor(server):
    recorder = FaultRecorder()
    link = SerialLink(LinkConfig(server.path, init_sequence=('manual',)), on_fault=recorder)
    link.open()
    link.set_demand(0x0333)
    assert wait_for(lambda: server.emulator.speed_word == 0x0333)
    server.inject_output(b'\x00\xff')
    assert recorder.event.wait(1.0)
    assert recorder.faults == [LinkFault.GARBAGE]
    assert wait_for(lambda: link.stats().garbage_bytes == 2)
    assert wait_for(lambda: texts(server.emulator)[-4:] == ['CV0000', 'SS', 'AR', 'SS'])
    assert not server.emulator.enabled
    link.close()
