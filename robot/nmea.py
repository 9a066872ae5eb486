"""NMEA 0183 decode: bytes in, vetted positions and headings out (pure: no I/O, no clock).

`NmeaDecoder.feed(data)` frames a byte stream split anywhere into sentences, verifies
each checksum, parses it with pynmea2 and vets it the way gpsd does, returning
`NmeaPosition` and `NmeaHeading` records; everything it skips is counted by reason in
`rejected` (never an exception). A driver stamps the records with its receipt time
(`to_fix(t_s)`, `to_reading(t_s)`).

What counts as "no fix" (gpsd's rules, checked against its regression logs in
tests/robot/test_nmea_gpsd.py): GGA quality 0, no satellites used, or the same UTC time
as the previous GGA (a receiver repeating its last fix); RMC/GLL status V or mode N; GNS
with every mode N or navigational status V; empty or impossible coordinates. Never a fix
at 0,0 from empty fields.

Sentences: GGA, RMC, GLL, GNS (positions), GSA (DOPs), VTG (speed/course), GST (sigmas),
ZDA (date); HDG, HDM (magnetic), HDT, THS (true) headings. Other sentences are counted
in `ignored` by type.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta

import pynmea2

from nav.frames import wrap_heading_deg
from nav.samples import CompassReading, GpsFix
from robot.nmea_config import NmeaConfig

KNOT_MPS = 1852.0 / 3600.0
KMH_MPS = 1.0 / 3.6
MAX_GGA_QUALITY = 9   # NMEA 0183 defines 0-8; some receivers report 9 (SBAS)
MAX_SATELLITES = 255  # satellites in use: anything larger is a corrupt field

# Rejection reasons (keys of NmeaDecoder.rejected).
REASONS = (
    "garbage",         # bytes outside any sentence (no '$' or '!')
    "binary",          # control or non-ASCII bytes inside a sentence
    "too_long",        # body over max_body_chars, or no line end for that long
    "truncated",       # a sentence cut off by the start of the next one
    "gap",             # a partial sentence dropped because the link broke
    "no_checksum",     # no '*hh' (refused by default)
    "checksum",        # XOR checksum mismatch
    "malformed",       # a field that does not parse, too few fields
    "talker",          # a position from a talker that is not a GNSS
    "no_fix_quality",  # GGA quality 0
    "no_fix_status",   # RMC/GLL status V, GNS navigational status V
    "no_fix_mode",     # FAA mode N (data not valid)
    "no_satellites",   # GGA with 0 (or no) satellites in use
    "stale_gga",       # GGA repeating the previous GGA's time
    "empty_fields",    # position or heading fields left empty by the receiver
    "bad_coordinates",  # latitude/longitude out of range, minutes >= 60
)

_POSITION_TYPES = frozenset({"GGA", "RMC", "GLL", "GNS"})
_HEADING_TYPES = frozenset({"HDG", "HDT", "HDM", "THS"})
_HEADING_RANK = {"THS": 0, "HDT": 1, "HDG": 2, "HDM": 3}  # which kind headings come from
HEADING_FALLBACK = 3  # valid headings of another kind in a row: the chosen kind has stopped
_AUX_TYPES = frozenset({"GSA", "VTG", "GST", "ZDA"})
_HANDLED = _POSITION_TYPES | _HEADING_TYPES | _AUX_TYPES
# FAA mode indicator -> GGA-style quality.
_MODE_QUALITY = {"A": 1, "D": 2, "P": 3, "R": 4, "F": 5, "E": 6, "M": 7, "S": 8}
_SPLIT = re.compile(rb"(?=[$!])")
_LINE_END = re.compile(rb"[\r\n]")
_RESUME = re.compile(rb"[\r\n$!]")  # where dropping a line that never ended stops
_NON_PRINTABLE = re.compile(rb"[^\x20-\x7e]")
_HEX = frozenset(b"0123456789abcdefABCDEF")


@dataclass(frozen=True)
class NmeaPosition:
    """One vetted position sentence, with what the stream said about the same epoch."""

    sentence: str                  # GGA, RMC, GLL or GNS
    talker: str
    lat_deg: float
    lon_deg: float
    quality: int                   # GGA quality, or from the FAA mode for RMC/GLL/GNS
    alt_m: float | None = None     # above mean sea level
    num_satellites: int | None = None
    hdop: float | None = None
    utc_time_s: float | None = None  # seconds of the UTC day
    utc_s: float | None = None       # POSIX seconds, when the date is known
    sigma_lat_m: float | None = None  # GST 1-sigma north
    sigma_lon_m: float | None = None  # GST 1-sigma east
    speed_mps: float | None = None
    course_deg: float | None = None   # true course over ground

    def to_fix(self, t_s: float) -> GpsFix:
        return GpsFix(t_s=t_s, lat_deg=self.lat_deg, lon_deg=self.lon_deg,
                      alt_m=self.alt_m if self.alt_m is not None else 0.0,
                      quality=self.quality, num_satellites=self.num_satellites or 0,
                      hdop=self.hdop, sigma_e_m=self.sigma_lon_m,
                      sigma_n_m=self.sigma_lat_m, utc_s=self.utc_s)

    def iso_time(self) -> str | None:
        """ISO 8601 UTC: the full date-time when the date is known, else the time of day."""
        if self.utc_s is not None:
            stamp = datetime.fromtimestamp(self.utc_s, UTC)
            return stamp.strftime("%Y-%m-%dT%H:%M:%S.") + f"{stamp.microsecond // 1000:03d}Z"
        if self.utc_time_s is not None:
            ms = round(self.utc_time_s * 1000.0)
            h, rem = divmod(ms, 3_600_000)
            m, rem = divmod(rem, 60_000)
            return f"{h:02d}:{m:02d}:{rem // 1000:02d}.{rem % 1000:03d}Z"
        return None


@dataclass(frozen=True)
class NmeaHeading:
    """One heading sentence: degrees clockwise from north, [0, 360)."""

    sentence: str    # HDG, HDM, HDT or THS
    talker: str
    heading_deg: float
    is_true: bool

    def to_reading(self, t_s: float) -> CompassReading:
        return CompassReading(t_s=t_s, heading_deg=self.heading_deg, is_true=self.is_true)


NmeaRecord = NmeaPosition | NmeaHeading


class _Reject(Exception):
    """Internal: a sentence refused for `reason` (caught in the decoder, never escapes)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _field(msg: pynmea2.NMEASentence, name: str) -> str:
    idx = type(msg).name_to_idx[name]
    return msg.data[idx].strip() if idx < len(msg.data) else ""


def _float(text: str) -> float | None:
    """A numeric field; None when empty; _Reject('malformed') when it does not parse."""
    if text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        raise _Reject("malformed") from None
    if not math.isfinite(value):
        raise _Reject("malformed")
    return value


def _int(text: str) -> int | None:
    value = _float(text)
    if value is None:
        return None
    if value != int(value):
        raise _Reject("malformed")
    return int(value)


def _nonneg(text: str) -> float | None:
    """A quantity that cannot be negative (DOP, sigma, speed): _Reject('malformed') if it is."""
    value = _float(text)
    if value is not None and value < 0.0:
        raise _Reject("malformed")
    return value


def _count(text: str, high: int) -> int | None:
    """A small whole number in [0, high] (fix quality, satellites): else 'malformed'."""
    value = _int(text)
    if value is not None and not 0 <= value <= high:
        raise _Reject("malformed")
    return value


def _time_of_day(text: str) -> float | None:
    """hhmmss[.sss] -> seconds of the day."""
    if text == "":
        return None
    if len(text) < 6 or not text[:6].isdigit():
        raise _Reject("malformed")
    h, m = int(text[0:2]), int(text[2:4])
    s = _float(text[4:])
    if s is None or h > 23 or m > 59 or not 0.0 <= s < 61.0:
        raise _Reject("malformed")
    return h * 3600.0 + m * 60.0 + s


def _date_ddmmyy(text: str) -> date | None:
    """ddmmyy (RMC); a broken date (a receiver after a week rollover) is just unknown."""
    if len(text) != 6 or not text.isdigit():
        return None
    yy = int(text[4:6])
    try:
        return date(2000 + yy if yy < 80 else 1900 + yy, int(text[2:4]), int(text[0:2]))
    except ValueError:
        return None


def _angle(text: str, hemi: str, max_deg: float, positive: str, negative: str) -> float:
    """[d]ddmm.mmm + hemisphere -> signed degrees, vetted."""
    if text == "" or hemi == "":
        raise _Reject("empty_fields")
    if hemi not in (positive, negative):
        raise _Reject("bad_coordinates")
    dot = text.find(".")
    split = (dot if dot >= 0 else len(text)) - 2
    if split < 0 or not text[:split].isdigit() and split > 0:
        raise _Reject("bad_coordinates")
    try:
        whole = int(text[:split]) if split > 0 else 0
        minutes = float(text[split:])
    except ValueError:
        raise _Reject("bad_coordinates") from None
    if not (math.isfinite(minutes) and 0.0 <= minutes < 60.0):
        raise _Reject("bad_coordinates")
    value = whole + minutes / 60.0
    if value > max_deg:
        raise _Reject("bad_coordinates")
    return -value if hemi == negative else value


def _lat_lon(msg: pynmea2.NMEASentence) -> tuple[float, float]:
    lat = _angle(_field(msg, "lat"), _field(msg, "lat_dir"), 90.0, "N", "S")
    lon = _angle(_field(msg, "lon"), _field(msg, "lon_dir"), 180.0, "E", "W")
    return lat, lon


def _faa_quality(mode: str) -> int:
    """Quality from an FAA mode indicator (NMEA 2.3+); N means the data are not valid."""
    if mode == "":
        return 1
    if mode[0] == "N":
        raise _Reject("no_fix_mode")
    return _MODE_QUALITY.get(mode[0], 1)


class NmeaDecoder:
    """Frames, checks and decodes NMEA 0183; keeps the per-stream state gpsd keeps.

    Not thread-safe: one decoder per stream, fed from one thread.
    """

    def __init__(self, config: NmeaConfig | None = None) -> None:
        self.config = config if config is not None else NmeaConfig()
        self.sentences = 0                 # framed sentences (accepted or not)
        self.rejected: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()   # well-formed sentences of other types
        self.accepted: Counter[str] = Counter()  # valid sentences by type (aux ones too)
        self.same_epoch = 0                # repeats of an epoch's position, not re-emitted
        self.same_heading = 0              # an epoch's heading again in another sentence
        self._buf = bytearray()
        self._discarding = False
        self._gps_talkers = frozenset(self.config.gps_talkers)
        self._last_gga_time: float | None = None
        self._last_emitted: tuple[float | None, float, float] | None = None
        self._last_gga_fix_time: float | None = None  # UTC time of the last valid GGA/GNS
        self._last_rmc_time: float | None = None      # ... of the last valid RMC/GLL
        self._last_gga_fix: tuple[float, float, float] | None = None
        self._gga_follows_rmc = False  # this receiver sends its epoch's GGA after the RMC
        self._awaiting_gga: float | None = None  # an RMC epoch held back for its GGA
        self._date: tuple[date, float] | None = None  # latest date with its time of day
        self._gst: tuple[float | None, float | None, float | None] | None = None
        self._velocity: tuple[float | None, float | None, float | None] | None = None
        self._epoch_time: float | None = None     # UTC time of the latest timed sentence
        self._gsa_hdop: float | None = None
        self._heading_kind: str | None = None    # the sentence the headings come from
        self._heading_epoch: float | None = None  # _epoch_time when the last one was emitted
        self._other_headings = 0  # valid headings of other kinds since the last of that one

    # ---- framing --------------------------------------------------------------------------
    def feed(self, data: bytes) -> list[NmeaRecord]:
        """Decode every complete sentence in `data` (plus what earlier calls left over).

        Where the stream is split does not change what comes out: a run of bytes with no
        line end longer than any sentence is decoded up to its last '$'/'!' (as if the line
        had gone on) and only what cannot be a sentence is dropped, up to the next line end
        or sentence start, so a valid sentence behind a burst of noise is not lost.
        """
        out: list[NmeaRecord] = []
        buf = self._buf
        buf += data
        start = 0
        n = len(buf)
        while start < n:
            if self._discarding:
                m = _RESUME.search(buf, start)
                if m is None:
                    start = n
                    break
                self._discarding = False
                start = m.end() if m.group() in (b"\r", b"\n") else m.start()
                continue
            m = _LINE_END.search(buf, start)
            if m is None:
                break
            end = m.start()
            if end > start:
                self._line(bytes(buf[start:end]), out)
            start = end + 1
        del buf[:start]
        cap = self.config.max_body_chars + 16
        if len(buf) > cap:
            last = max(buf.rfind(b"$"), buf.rfind(b"!"))
            if last > 0:  # what lies before the last sentence start is complete
                self._line(bytes(buf[:last]), out, continued=True)
                del buf[:last]
            if len(buf) > cap:
                # No line end for longer than any sentence: drop it and what follows, to
                # the next line end or sentence start (counted once).
                self.sentences += 1
                self.rejected["too_long" if buf[:1] in (b"$", b"!") else "garbage"] += 1
                self._discarding = True
                buf.clear()
        return out

    def flush(self) -> list[NmeaRecord]:
        """At the end of a file: decode a last line that has no line end."""
        out: list[NmeaRecord] = []
        if self._buf and not self._discarding:
            self._line(bytes(self._buf), out)
        self._buf.clear()
        self._discarding = False
        return out

    def break_stream(self) -> None:
        """The link broke: what was buffered can never be completed (counted as `gap`)."""
        if self._buf.strip() and not self._discarding:
            self.sentences += 1
            self.rejected["gap"] += 1
        self._buf.clear()
        self._discarding = False

    def decode_line(self, line: bytes | str) -> list[NmeaRecord]:
        """Decode one line (it may hold several sentences run together)."""
        out: list[NmeaRecord] = []
        raw = line.encode("latin-1", "replace") if isinstance(line, str) else bytes(line)
        self._line(raw.strip(b"\r\n"), out)
        return out

    def _line(self, line: bytes, out: list[NmeaRecord], continued: bool = False) -> None:
        """The sentences of one line; `continued`: the line goes on after `line` (its last
        piece is cut off by the next sentence's start)."""
        pieces = _SPLIT.split(line)
        last = len(pieces) if continued else len(pieces) - 1
        for k, piece in enumerate(pieces):
            if k == 0 and not piece.startswith((b"$", b"!")):
                if piece.strip(b" \t\x00"):
                    self.sentences += 1
                    self.rejected["garbage"] += 1
                continue
            if piece in (b"$", b"!"):
                continue  # "$$GPGGA": a doubled start (ST Teseo), as gpsd accepts it
            self.sentences += 1
            try:
                record = self._sentence(piece, cut=k < last)
                if record is not None:
                    self.accepted[record.sentence] += 1
            except _Reject as rej:
                self.rejected[rej.reason] += 1
                continue
            except Exception:  # noqa: BLE001 - pynmea2 internals: a malformed sentence
                self.rejected["malformed"] += 1
                continue
            if record is not None:
                out.append(record)

    # ---- one sentence ---------------------------------------------------------------------
    def _sentence(self, piece: bytes, cut: bool) -> NmeaRecord | None:
        text = piece.rstrip(b" \t")
        if _NON_PRINTABLE.search(text):
            raise _Reject("binary")
        star = text.find(b"*")
        if star < 0:
            body = text[1:]
            if len(body) > self.config.max_body_chars:
                raise _Reject("too_long")
            if cut:
                raise _Reject("truncated")
            if self.config.require_checksum:
                raise _Reject("no_checksum")
        else:
            body = text[1:star]
            tail = text[star + 1:]
            if len(body) > self.config.max_body_chars:
                raise _Reject("too_long")
            if len(tail) < 2:
                raise _Reject("truncated" if cut else "no_checksum")
            if len(tail) > 2 or tail[0] not in _HEX or tail[1] not in _HEX:
                raise _Reject("malformed")
            xor = 0
            for b in body:
                xor ^= b
            if xor != int(tail, 16):
                raise _Reject("checksum")
        if len(body) < 5 or body.startswith(b"P") or not body[:5].isalpha():
            # Proprietary ($P...), AIS (!AIVDM), queries: not ours to decode.
            self.ignored[body[:5].decode("ascii", "replace") or "?"] += 1
            return None
        talker = body[0:2].decode("ascii")
        kind = body[2:5].decode("ascii")
        if kind not in _HANDLED:
            self.ignored[kind] += 1
            return None
        if kind == "THS":  # not in pynmea2's table: heading, mode (NMEA 4.1)
            fields = body.decode("ascii").split(",")[1:]
            return self._one_heading(self._ths(talker, fields))
        try:
            msg = pynmea2.parse("$" + body.decode("ascii"), check=False)
        except pynmea2.ParseError:
            raise _Reject("malformed") from None
        if kind in _POSITION_TYPES:
            return self._position(kind, talker, msg)
        if kind in _HEADING_TYPES:
            return self._one_heading(self._heading(kind, talker, msg))
        self._aux(kind, msg)
        self.accepted[kind] += 1
        return None

    def _aux(self, kind: str, msg: pynmea2.NMEASentence) -> None:
        if kind == "GST":
            t = _time_of_day(_field(msg, "timestamp"))
            sig_lat = _float(_field(msg, "std_dev_latitude"))
            sig_lon = _float(_field(msg, "std_dev_longitude"))
            if sig_lat is None or sig_lon is None or sig_lat < 0.0 or sig_lon < 0.0:
                raise _Reject("empty_fields")
            self._gst = (t, sig_lat, sig_lon)
            self._note_time(t)
        elif kind == "VTG":
            course = _float(_field(msg, "true_track"))
            knots = _nonneg(_field(msg, "spd_over_grnd_kts"))
            kmh = _nonneg(_field(msg, "spd_over_grnd_kmph"))
            mode = _field(msg, "faa_mode")
            if mode.startswith("N"):
                raise _Reject("no_fix_mode")
            speed = knots * KNOT_MPS if knots is not None else (
                kmh * KMH_MPS if kmh is not None else None)
            if speed is None and course is None:
                raise _Reject("empty_fields")
            self._velocity = (self._epoch_time, speed, course)
        elif kind == "GSA":
            self._gsa_hdop = _nonneg(_field(msg, "hdop"))
        elif kind == "ZDA":
            t = _time_of_day(_field(msg, "timestamp"))
            day, month, year = (_int(_field(msg, k)) for k in ("day", "month", "year"))
            if t is not None and day and month and year:
                try:
                    self._date = (date(year, month, day), t)
                except ValueError:
                    raise _Reject("malformed") from None
            self._note_time(t)

    def _note_time(self, t: float | None) -> None:
        if t is not None:
            self._epoch_time = t

    def _aux_fresh(self, aux_t: float | None, t: float | None) -> bool:
        if aux_t is None or t is None:
            return aux_t is None and t is None
        age = (t - aux_t) % 86400.0
        return age <= self.config.aux_max_age_s

    def _posix(self, t: float | None) -> float | None:
        if t is None or self._date is None:
            return None
        day, day_t = self._date
        if t < day_t - 43200.0:        # past midnight since the date was read
            day = day + timedelta(days=1)
        elif t > day_t + 43200.0:      # a fix from just before that date's midnight
            day = day - timedelta(days=1)
        midnight = datetime(day.year, day.month, day.day, tzinfo=UTC).timestamp()
        return midnight + t

    def _position(self, kind: str, talker: str, msg: pynmea2.NMEASentence) -> NmeaPosition | None:
        t = _time_of_day(_field(msg, "timestamp"))
        alt = sats = hdop = None
        speed = course = None
        if kind == "GGA":
            quality = _count(_field(msg, "gps_qual"), MAX_GGA_QUALITY)
            previous, self._last_gga_time = self._last_gga_time, t
            if quality is None:
                raise _Reject("empty_fields")
            if quality == 0:
                raise _Reject("no_fix_quality")
            sats = _count(_field(msg, "num_sats"), MAX_SATELLITES)
            if not sats:
                raise _Reject("no_satellites")
            if t is not None and t == previous:
                raise _Reject("stale_gga")
            hdop = _nonneg(_field(msg, "horizontal_dil"))
            alt = _float(_field(msg, "altitude"))
        elif kind == "RMC":
            status = _field(msg, "status")
            if status != "A":
                raise _Reject("no_fix_status" if status else "empty_fields")
            quality = _faa_quality(_field(msg, "mode_indicator"))
            # (An NMEA 4.1 navigational status V after the mode: gpsd still reports the
            # fix, furuno_gl_ga.log; so do we.)
            knots = _nonneg(_field(msg, "spd_over_grnd"))
            speed = knots * KNOT_MPS if knots is not None else None
            course = _float(_field(msg, "true_course"))
            self._velocity = (t, speed, course)
            day = _date_ddmmyy(_field(msg, "datestamp"))
            if day is not None and t is not None:
                self._date = (day, t)
        elif kind == "GLL":
            status = _field(msg, "status")
            if status != "A":
                raise _Reject("no_fix_status" if status else "empty_fields")
            quality = _faa_quality(_field(msg, "faa_mode"))
        else:  # GNS
            modes = _field(msg, "mode_indicator")
            if modes == "":
                raise _Reject("empty_fields")
            if set(modes) <= {"N"}:
                raise _Reject("no_fix_mode")
            if len(msg.data) > 12 and msg.data[12].strip() == "V":
                raise _Reject("no_fix_status")
            quality = max(_MODE_QUALITY.get(c, 0) for c in modes) or 1
            sats = _count(_field(msg, "num_sats"), MAX_SATELLITES)
            hdop = _nonneg(_field(msg, "hdop"))
            alt = _float(_field(msg, "altitude"))
        lat, lon = _lat_lon(msg)
        if talker not in self._gps_talkers:
            raise _Reject("talker")
        self._note_time(t)
        if self.config.one_fix_per_epoch and t is not None and self._merged(kind, t, lat, lon):
            self.same_epoch += 1
            self.accepted[kind] += 1
            return None
        self._last_emitted = (t, lat, lon)
        sig_lat = sig_lon = None
        if self._gst is not None and self._aux_fresh(self._gst[0], t):
            sig_lat, sig_lon = self._gst[1], self._gst[2]
        if speed is None and self._velocity is not None and self._aux_fresh(
                self._velocity[0], t):
            speed, course = self._velocity[1], self._velocity[2]
        if course is not None:
            course = float(wrap_heading_deg(course))
        return NmeaPosition(sentence=kind, talker=talker, lat_deg=lat, lon_deg=lon,
                            quality=quality, alt_m=alt, num_satellites=sats,
                            hdop=hdop if hdop is not None else (
                                self._gsa_hdop if kind in ("RMC", "GLL") else None),
                            utc_time_s=t, utc_s=self._posix(t), sigma_lat_m=sig_lat,
                            sigma_lon_m=sig_lon, speed_mps=speed, course_deg=course)

    def _ths(self, talker: str, fields: list[str]) -> NmeaHeading:
        heading = _float(fields[0].strip()) if fields else None
        mode = fields[1].strip() if len(fields) > 1 else ""
        if heading is None:
            raise _Reject("empty_fields")
        if mode == "V":  # A autonomous, E estimated, M manual, S simulator, V not valid
            raise _Reject("no_fix_status")
        return self._heading_record("THS", talker, heading, True)

    def _merged(self, kind: str, t: float, lat: float, lon: float) -> bool:
        """True when this position belongs to an epoch whose fix comes from another sentence.

        GGA/GNS carry quality, satellites and altitude, so they make the epoch's fix; an
        RMC or GLL only when the receiver sends no GGA for that epoch, or one with another
        position (some receivers label sentences of different epochs with one time:
        bundg_zeus_9.log). A repeat of the epoch's time and position is merged. A
        receiver that sends RMC before GGA is learnt from the first epoch where a GGA
        follows its RMC; after that its RMC is held back for the GGA (if the GGA then
        fails to come, the pattern is unlearnt at the next epoch: that epoch has no fix).
        """
        here = (t, lat, lon)
        if kind in ("GGA", "GNS"):
            if here == self._last_gga_fix:
                return True
            self._last_gga_fix = here
            self._last_gga_fix_time = t
            if self._last_rmc_time == t:
                self._gga_follows_rmc = True
            self._awaiting_gga = None
            return False
        previous_rmc, self._last_rmc_time = self._last_rmc_time, t
        if here == self._last_gga_fix:
            return True
        if self._gga_follows_rmc:
            if self._awaiting_gga is None or self._awaiting_gga == t:
                self._awaiting_gga = t
                return True
            self._gga_follows_rmc = False  # the last epoch's GGA never came
            self._awaiting_gga = None
        return previous_rmc == t and self._last_emitted == here

    def _one_heading(self, record: NmeaHeading) -> NmeaHeading | None:
        """The record, or None when it repeats this epoch's heading in another sentence.

        A receiver that sends one heading in two sentences (a dual-antenna receiver's THS
        and HDT: skytraq-PX1172RH_DS.log; a compass's HDG and HDT) must give one reading,
        or the EKF takes one measurement's error twice. Headings come from one kind: the
        best one the stream sends (_HEADING_RANK: THS carries a validity mode, then HDT,
        then the magnetic ones); a better kind takes over, without a second reading in
        the epoch that it first appears in; if the chosen kind stops (HEADING_FALLBACK
        valid headings of another kind in a row), the other kind takes over."""
        if not self.config.one_heading_per_epoch:
            return record
        kind = record.sentence
        same_epoch = self._epoch_time is not None and self._epoch_time == self._heading_epoch
        chosen = self._heading_kind
        if chosen is None or _HEADING_RANK[kind] < _HEADING_RANK[chosen]:
            self._heading_kind, self._other_headings = kind, 0
            if chosen is not None and same_epoch:
                return self._repeat(record)
        elif kind != chosen:
            self._other_headings += 1
            if self._other_headings < HEADING_FALLBACK:
                return self._repeat(record)
            self._heading_kind, self._other_headings = kind, 0
        else:
            self._other_headings = 0
        self._heading_epoch = self._epoch_time
        return record

    def _repeat(self, record: NmeaHeading) -> None:
        self.same_heading += 1
        self.accepted[record.sentence] += 1
        return None

    def _heading(self, kind: str, talker: str, msg: pynmea2.NMEASentence) -> NmeaHeading:
        heading = _float(_field(msg, "heading"))
        if heading is None:
            raise _Reject("empty_fields")
        is_true = kind == "HDT"
        if kind == "HDG":
            deviation = _float(_field(msg, "deviation"))
            if deviation is not None:
                heading += deviation if _field(msg, "dev_dir") != "W" else -deviation
            variation = _float(_field(msg, "variation"))
            if self.config.hdg_apply_variation and variation is not None:
                heading += variation if _field(msg, "var_dir") != "W" else -variation
                is_true = True
        return self._heading_record(kind, talker, heading, is_true)

    @staticmethod
    def _heading_record(kind: str, talker: str, heading: float, is_true: bool) -> NmeaHeading:
        if not -360.0 <= heading <= 720.0:
            raise _Reject("malformed")
        return NmeaHeading(sentence=kind, talker=talker,
                           heading_deg=float(wrap_heading_deg(heading)), is_true=is_true)


def with_receipt(record: NmeaRecord, t_s: float) -> GpsFix | CompassReading:
    """The nav/samples.py sample of a decoded record, stamped with its receipt time."""
    if isinstance(record, NmeaPosition):
        return record.to_fix(t_s)
    return record.to_reading(t_s)


