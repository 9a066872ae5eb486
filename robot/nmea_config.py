"""Schema of the NMEA 0183 decoder (robot/nmea.py): what a sentence must satisfy to count.

Loading goes through config.loader, so a bad value is one line naming the file and field.
"""

from __future__ import annotations

import pydantic
from pydantic import Field

from config.errors import STRICT_CONFIG

_STRICT = pydantic.ConfigDict(**STRICT_CONFIG, frozen=True)

# GPS, GLONASS, Galileo, BeiDou (old BD and NMEA 4.11 GB), QZSS, NavIC, combined GNSS.
DEFAULT_GPS_TALKERS = ("GP", "GN", "GL", "GA", "BD", "GB", "GQ", "GI")


class NmeaConfig(pydantic.BaseModel):
    """How strict the decoder is. The defaults follow NMEA 0183 and gpsd's vetting."""

    model_config = _STRICT

    # NMEA 0183 caps a sentence at 82 characters; the body is what lies between '$' and
    # '*'. Some RTK receivers print 8 decimals of minutes and exceed it: raise the cap.
    max_body_chars: int = Field(82, ge=10, le=4096)
    require_checksum: bool = True
    # Position sentences from other talkers are counted as `talker` and skipped.
    gps_talkers: tuple[str, ...] = DEFAULT_GPS_TALKERS
    # HDG: report sensor heading + deviation (magnetic, the EKF adds its declination), or,
    # when true and the sentence carries a variation, the true heading (is_true=True).
    hdg_apply_variation: bool = False
    # GST sigmas and RMC/VTG speed and course are attached to a fix when their UTC time
    # is at most this much older than the fix's (GST often follows its GGA: the previous
    # epoch's sigma is the best one available when the fix is delivered).
    aux_max_age_s: float = Field(2.0, ge=0.0)
    # One fix per epoch: a receiver sending GGA (or GNS) gets its fixes from those (they
    # carry quality, satellites, altitude); RMC/GLL then only add speed, course and the
    # date. RMC/GLL give fixes when no valid GGA/GNS came within aux_max_age_s. False:
    # every valid position sentence is a fix (what gpsd's per-sentence reports show).
    one_fix_per_epoch: bool = True
    # One heading per epoch: a receiver that sends each heading in two sentences (THS and
    # HDT, HDG and HDT) gives one reading, from the best kind it sends (THS, HDT, HDG,
    # HDM), the others counted as same_heading. False: every valid heading sentence is a
    # reading (the EKF would then take one measurement's error twice).
    one_heading_per_epoch: bool = True
