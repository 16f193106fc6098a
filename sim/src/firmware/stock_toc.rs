//! The log and parameter tables of contents of a stock Crazyflie 2.1 firmware, as facts: every
//! group, name, type and flag, and the parameters' boot values where the sources give them.
//!
//! Modelled build: bitcraze/crazyflie-firmware 2026.08-2-g2a18fc29 (commit 2a18fc29, 21 Aug 2026),
//! `make` with `configs/cf2_defconfig` (CONFIG_PLATFORM_CF2; Kconfig defaults otherwise): Kalman
//! and complementary estimators, every controller the build links (PID, Mellinger, INDI,
//! Brescianini, Lee), both sensor drivers (BMI088/BMP3xx and MPU9250/LPS25H), and every deck
//! driver the default configuration compiles (AI, active marker, buzzer, flow v1/v2, LED ring,
//! Lighthouse, Loco, Multi-ranger, OA, micro-SD, Z-ranger v2 (v1 is off by default), RPM, colour LED, camera). The
//! firmware links a variable into the TOC when its source file is compiled, whether or not a
//! deck is attached, so the deck drivers' entries are here too.
//!
//! The firmware orders entries by link order, and a group name declared in several source files
//! (`deck`, `system`, `kalman`, `lighthouse`, `motor`, ...) appears once per file there. Here
//! each group is one contiguous run, in the order its first declaration links, which is what
//! the simulator's TOC code expects; names and types are the same.

use super::toc::{CORE, EXTENDED, READ_ONLY};
use super::value::Kind;

/// One TOC entry of the stock firmware.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StockEntry {
    /// Group.
    pub group: &'static str,
    /// Name.
    pub name: &'static str,
    /// Storage type.
    pub kind: Kind,
    /// [`CORE`], [`READ_ONLY`] and [`EXTENDED`] (persistent) as the TOC carries them.
    pub flags: u8,
}

fn kind(code: &str) -> Kind {
    match code {
        "u8" => Kind::U8,
        "u16" => Kind::U16,
        "u32" => Kind::U32,
        "i8" => Kind::I8,
        "i16" => Kind::I16,
        "i32" => Kind::I32,
        "f32" => Kind::F32,
        "f16" => Kind::F16,
        _ => panic!("unknown type {code}"),
    }
}

fn flags(codes: &str) -> u8 {
    codes.chars().fold(0, |f, c| {
        f | match c {
            'c' => CORE,
            'r' => READ_ONLY,
            'p' => EXTENDED,
            _ => panic!("unknown flag {c}"),
        }
    })
}

/// The entries of `table` ([`LOG`] or [`PARAMS`]) in TOC order.
pub fn entries(table: &'static [(&'static str, &'static str)]) -> Vec<StockEntry> {
    table
        .iter()
        .flat_map(|&(group, list)| {
            list.split_whitespace().map(move |item| {
                let (name, rest) = item.split_once(':').expect("name:type");
                let (ty, fl) = rest.split_once('/').unwrap_or((rest, ""));
                StockEntry {
                    group,
                    name,
                    kind: kind(ty),
                    flags: flags(fl),
                }
            })
        })
        .collect()
}

/// Log variables, group by group: `name:type`, `/c` for a core variable.
pub const LOG: &[(&str, &str)] = &[
    ("activeMarker", "btSns:u8 i2cOk:u8"),
    (
        "motion",
        "motion:u8 deltaX:i16 deltaY:i16 shutter:u16 maxRaw:u8 minRaw:u8 Rawsum:u8 \
        outlierCount:u8 squal:u8 std:f32",
    ),
    ("ring", "fadeTime:f32"),
    ("deckStatus", "bcLighthouse4:u8 bcLoco:u8"),
    (
        "ranging",
        "state:u16 distance0:f32 distance1:f32 distance2:f32 distance3:f32 distance4:f32 \
        distance5:f32 distance6:f32 distance7:f32 pressure0:f32 pressure1:f32 pressure2:f32 \
        pressure3:f32 pressure4:f32 pressure5:f32 pressure6:f32 pressure7:f32",
    ),
    ("loco", "mode:u8/c spiWr:f32 spiRe:f32"),
    (
        "tdoa2",
        "d7-0:f32 d0-1:f32 d1-2:f32 d2-3:f32 d3-4:f32 d4-5:f32 d5-6:f32 d6-7:f32 cc0:f32 \
        cc1:f32 cc2:f32 cc3:f32 cc4:f32 cc5:f32 cc6:f32 cc7:f32 dist7-0:u16 dist0-1:u16 \
        dist1-2:u16 dist2-3:u16 dist3-4:u16 dist4-5:u16 dist5-6:u16 dist6-7:u16",
    ),
    (
        "twr",
        "rangingSuccessRate0:u8 rangingPerSec0:u8 rangingSuccessRate1:u8 rangingPerSec1:u8 \
        rangingSuccessRate2:u8 rangingPerSec2:u8 rangingSuccessRate3:u8 rangingPerSec3:u8 \
        rangingSuccessRate4:u8 rangingPerSec4:u8 rangingSuccessRate5:u8 rangingPerSec5:u8 \
        rangingSuccessRate6:u8 rangingPerSec6:u8 rangingSuccessRate7:u8 rangingPerSec7:u8",
    ),
    ("oa", "front:u16 back:u16 up:u16 left:u16 right:u16"),
    ("usd", "spiWrBps:f32 spiReBps:f32 fatWrBps:f32"),
    ("rpm", "m1:u16 m2:u16 m3:u16 m4:u16"),
    (
        "colorLedBot",
        "deckTemp:u8 throttlePct:u8 ledCurR:u16 ledCurG:u16 ledCurB:u16 ledCurW:u16",
    ),
    (
        "colorLedTop",
        "deckTemp:u8 throttlePct:u8 ledCurR:u16 ledCurG:u16 ledCurB:u16 ledCurW:u16",
    ),
    (
        "bcCam",
        "driverState:u8 linkState:u8 payload:u16 rxFrames:u16 txFrames:u16 rxBytes:u16 \
        txBytes:u16 crcErrors:u16 faults:u16 txCredit:u8 rxSlots:u8 txFlushes:u16 \
        lastErr:i32 controlDone:u8 schemaCount:u8",
    ),
    (
        "motor",
        "m1:u16/c m2:u16/c m3:u16/c m4:u16/c m1req:i32 m2req:i32 m3req:i32 m4req:i32",
    ),
    (
        "pm",
        "vbat:f32/c vbatMV:u16 extVbat:f32 extVbatMV:u16 extCurr:f32 chargeCurrent:f32 \
        state:i8/c batteryLevel:u8/c",
    ),
    (
        "radio",
        "rssi:u8/c isConnected:u8/c numRxBc:u16/c numRxUc:u16/c",
    ),
    (
        "gyro",
        "xRaw:i16 yRaw:i16 zRaw:i16 xVariance:f32 yVariance:f32 zVariance:f32 x:f32/c y:f32/c \
        z:f32/c",
    ),
    ("colAv", "latency:u32"),
    ("ext_pos", "X:f32 Y:f32 Z:f32"),
    (
        "locSrv",
        "x:f32/c y:f32/c z:f32/c qx:f32/c qy:f32/c qz:f32/c qw:f32/c",
    ),
    ("locSrvZ", "tick:u16/c"),
    ("crtp", "rxRate:u16 txRate:u16"),
    (
        "extrx_raw",
        "ch0:u16 ch1:u16 ch2:u16 ch3:u16 ch4:u16 ch5:u16 ch6:u16 ch7:u16",
    ),
    (
        "extrx",
        "thrust:f32 roll:f32 pitch:f32 rollRate:f32 pitchRate:f32 yawRate:f32 zVel:f32 \
        AltHold:u8 Arm:u8",
    ),
    (
        "health",
        "motorVarXM1:f32 motorVarYM1:f32 motorVarXM2:f32 motorVarYM2:f32 motorVarXM3:f32 \
        motorVarYM3:f32 motorVarXM4:f32 motorVarYM4:f32 motorPass:u8/c batterySag:f32 \
        batteryPass:u8/c motorTestCount:u16",
    ),
    ("memTst", "errCntW:u32"),
    (
        "range",
        "front:u16/c back:u16/c up:u16/c left:u16/c right:u16/c zrange:u16/c",
    ),
    (
        "sensfusion6",
        "qw:f32 qx:f32 qy:f32 qz:f32 gravityX:f32 gravityY:f32 gravityZ:f32 accZbase:f32 \
        isInit:u8 isCalibrated:u8",
    ),
    (
        "ctrltarget",
        "x:f32/c y:f32/c z:f32/c vx:f32/c vy:f32/c vz:f32/c ax:f32/c ay:f32/c az:f32/c \
        roll:f32/c pitch:f32/c yaw:f32/c thrust:f32/c mode_x:u8 mode_y:u8 mode_z:u8 \
        mode_roll:u8 mode_pitch:u8 mode_yaw:u8 mode_quat:u8",
    ),
    (
        "ctrltargetZ",
        "x:i16 y:i16 z:i16 vx:i16 vy:i16 vz:i16 ax:i16 ay:i16 az:i16",
    ),
    (
        "stabilizer",
        "roll:f32 pitch:f32 yaw:f32 thrust:f32 rtStab:f32 intToOut:u32",
    ),
    ("acc", "x:f32/c y:f32/c z:f32/c"),
    ("baro", "asl:f32/c temp:f32 pressure:f32/c"),
    ("mag", "x:f32/c y:f32/c z:f32/c"),
    (
        "controller",
        "ctr_yaw:i16 cmd_thrust:f32 cmd_roll:f32 cmd_pitch:f32 cmd_yaw:f32 r_roll:f32 \
        r_pitch:f32 r_yaw:f32 accelz:f32 actuatorThrust:f32 roll:f32 pitch:f32 yaw:f32 \
        rollRate:f32 pitchRate:f32 yawRate:f32",
    ),
    (
        "stateEstimate",
        "x:f32/c y:f32/c z:f32/c vx:f32/c vy:f32/c vz:f32/c ax:f32/c ay:f32/c az:f32/c \
        roll:f32/c pitch:f32/c yaw:f32/c qx:f32/c qy:f32/c qz:f32/c qw:f32/c",
    ),
    (
        "stateEstimateZ",
        "x:i16 y:i16 z:i16 vx:i16 vy:i16 vz:i16 ax:i16 ay:i16 az:i16 quat:u32 rateRoll:i16 \
        ratePitch:i16 rateYaw:i16",
    ),
    (
        "sys",
        "canfly:u8/c isFlying:u8/c isTumbled:u8/c testLogParam:i8",
    ),
    ("supervisor", "info:u16 accNorm:f32"),
    (
        "tdoaEngine",
        "stRx:f32 stEst:f32 stTime:f32 stFound:f32 stCc:f32 stHit:f32 stMiss:f32 cc:f32 \
        tof:u16 tdoa:f32",
    ),
    ("kalman_pred", "predNX:f32 predNY:f32 measNX:f32 measNY:f32"),
    (
        "lighthouse",
        "validAngles:u8 rawAngle0x:f32 rawAngle0y:f32 rawAngle1x:f32 rawAngle1y:f32 \
        angle0x:f32 angle0y:f32 angle1x:f32 angle1y:f32 angle0x_1:f32 angle0y_1:f32 \
        angle1x_1:f32 angle1y_1:f32 angle0x_2:f32 angle0y_2:f32 angle1x_2:f32 angle1y_2:f32 \
        angle0x_3:f32 angle0y_3:f32 angle1x_3:f32 angle1y_3:f32 rawAngle0xlh2:f32 \
        rawAngle0ylh2:f32 rawAngle1xlh2:f32 rawAngle1ylh2:f32 angle0x_0lh2:f32 \
        angle0y_0lh2:f32 angle1x_0lh2:f32 angle1y_0lh2:f32 width0:u16 width1:u16 width2:u16 \
        width3:u16 comSync:u8 bsAvailable:u16/c bsReceive:u16/c bsActive:u16/c bsCalUd:u16/c \
        bsCalCon:u16/c status:u8/c posRt:f32 estBs0Rt:f32 estBs1Rt:f32 x:f32/c y:f32/c \
        z:f32/c delta:f32 bsGeoVal:u16/c bsCalVal:u16/c disProb:f32",
    ),
    (
        "pid_attitude",
        "roll_outP:f32 roll_outI:f32 roll_outD:f32 roll_outFF:f32 pitch_outP:f32 \
        pitch_outI:f32 pitch_outD:f32 pitch_outFF:f32 yaw_outP:f32 yaw_outI:f32 yaw_outD:f32 \
        yaw_outFF:f32",
    ),
    (
        "pid_rate",
        "roll_outP:f32 roll_outI:f32 roll_outD:f32 roll_outFF:f32 pitch_outP:f32 \
        pitch_outI:f32 pitch_outD:f32 pitch_outFF:f32 yaw_outP:f32 yaw_outI:f32 yaw_outD:f32 \
        yaw_outFF:f32",
    ),
    (
        "ctrlINDI",
        "cmd_thrust:f32 cmd_roll:f32 cmd_pitch:f32 cmd_yaw:f32 r_roll:f32 r_pitch:f32 \
        r_yaw:f32 u_act_dyn_p:f32 u_act_dyn_q:f32 u_act_dyn_r:f32 du_p:f32 du_q:f32 du_r:f32 \
        ang_accel_ref_p:f32 ang_accel_ref_q:f32 ang_accel_ref_r:f32 rate_d[0]:f32 \
        rate_d[1]:f32 rate_d[2]:f32 uf_p:f32 uf_q:f32 uf_r:f32 Omega_f_p:f32 Omega_f_q:f32 \
        Omega_f_r:f32 n_p:f32 n_q:f32 n_r:f32",
    ),
    (
        "ctrlMel",
        "cmd_thrust:f32 cmd_roll:f32 cmd_pitch:f32 cmd_yaw:f32 r_roll:f32 r_pitch:f32 \
        r_yaw:f32 accelz:f32 zdx:f32 zdy:f32 zdz:f32 i_err_x:f32 i_err_y:f32 i_err_z:f32",
    ),
    (
        "posCtrlIndi",
        "posRef_x:f32 posRef_y:f32 posRef_z:f32 velS_x:f32 velS_y:f32 velS_z:f32 velRef_x:f32 \
        velRef_y:f32 velRef_z:f32 angS_roll:f32 angS_pitch:f32 angS_yaw:f32 angF_roll:f32 \
        angF_pitch:f32 angF_yaw:f32 accRef_x:f32 accRef_y:f32 accRef_z:f32 accS_x:f32 \
        accS_y:f32 accS_z:f32 accF_x:f32 accF_y:f32 accF_z:f32 accFT_x:f32 accFT_y:f32 \
        accFT_z:f32 accErr_x:f32 accErr_y:f32 accErr_z:f32 phi_tilde:f32 theta_tilde:f32 \
        T_tilde:f32 T_inner:f32 T_inner_f:f32 T_incremented:f32 cmd_phi:f32 cmd_theta:f32",
    ),
    (
        "posCtl",
        "targetVX:f32 targetVY:f32 targetVZ:f32 targetX:f32 targetY:f32 targetZ:f32 \
        bodyVX:f32 bodyVY:f32 bodyX:f32 bodyY:f32 Xp:f32 Xi:f32 Xd:f32 Xff:f32 Yp:f32 Yi:f32 \
        Yd:f32 Yff:f32 Zp:f32 Zi:f32 Zd:f32 Zff:f32 VXp:f32 VXi:f32 VXd:f32 VXff:f32 VYp:f32 \
        VYi:f32 VYd:f32 VYff:f32 VZp:f32 VZi:f32 VZd:f32 VZff:f32",
    ),
    (
        "ctrlLee",
        "KR_x:f32 KR_y:f32 KR_z:f32 Kw_x:f32 Kw_y:f32 Kw_z:f32 Kpos_Px:f32 Kpos_Py:f32 \
        Kpos_Pz:f32 Kpos_Dx:f32 Kpos_Dy:f32 Kpos_Dz:f32 thrustSi:f32 torquex:f32 torquey:f32 \
        torquez:f32 rpyx:f32 rpyy:f32 rpyz:f32 rpydx:f32 rpydy:f32 rpydz:f32 error_posx:f32 \
        error_posy:f32 error_posz:f32 error_velx:f32 error_vely:f32 error_velz:f32 \
        omegax:f32 omegay:f32 omegaz:f32 omegarx:f32 omegary:f32 omegarz:f32",
    ),
    (
        "kalman",
        "stateX:f32 stateY:f32 stateZ:f32 statePX:f32 statePY:f32 statePZ:f32 stateD0:f32 \
        stateD1:f32 stateD2:f32 varX:f32 varY:f32 varZ:f32 varPX:f32 varPY:f32 varPZ:f32 \
        varD0:f32 varD1:f32 varD2:f32 q0:f32 q1:f32 q2:f32 q3:f32 rtUpdate:f32 rtPred:f32 \
        rtFinal:f32",
    ),
    ("outlierf", "lhWin:i32"),
    ("estimator", "rtApnd:f32 rtRej:f32"),
    ("posEstAlt", "estimatedZ:f32 estVZ:f32 velocityZ:f32"),
    ("DTR_P2P", "rx_state:u8 tx_state:u8"),
];

/// Parameters, group by group: `name:type`, flags after `/`: `c` core, `r` read-only,
/// `p` persistent.
pub const PARAMS: &[(&str, &str)] = &[
    ("radiotest", "channel:u8 power:i8 contwave:u8"),
    (
        "activeMarker",
        "front:u8/cp back:u8/cp left:u8/cp right:u8/cp mode:u8/cp poll:u8",
    ),
    (
        "deck",
        "bcActiveMarker:u8/cr bcAI:u8/cr bcBuzzer:u8/cr bcFlow:u8/cr bcFlow2:u8/cr \
        bcLedRing:u8/cr bcLighthouse4:u8/cr bcDWM1000:u8/cr bcLoco:u8/cr bcMultiranger:u8/cr \
        bcOA:u8/r bcUSD:u8/cr bcZRanger2:u8/cr bcColorLedBot:u8/cr \
        bcColorLedTop:u8/cr bcCam:u8/cr bcCamLink:u8/r",
    ),
    ("motion", "disable:u8 adaptive:u8 flowStdFixed:f32/cp"),
    (
        "ring",
        "effect:u8/cp neffect:u32/cr solidRed:u8/c solidGreen:u8/c solidBlue:u8/c \
        headlightEnable:u8/c emptyCharge:f32/c fullCharge:f32/c fadeColor:u32/c \
        fadeTime:f32/c",
    ),
    (
        "system",
        "highlight:u8/c storageStats:u8 storageReformat:u8 taskDump:u8/c selftestPassed:i8/cr \
        assertInfo:u8 testLogParam:u8 doAssert:u8",
    ),
    ("loco", "mode:u8/c fwdToEstimator:u8/c"),
    ("tdoa2", "stddev:f32"),
    ("tdoa3", "stddev:f32"),
    ("multiranger", "filterMask:u16"),
    ("usd", "canLog:u8/cr logging:u8/c"),
    ("colorLedBot", "wrgb8888:u32 brightCorr:u8"),
    ("colorLedTop", "wrgb8888:u32 brightCorr:u8"),
    ("deckTest", "bcColorLedBot:u8/cr bcColorLedTop:u8/cr"),
    ("led", "bitmask:u8"),
    (
        "motorPowerSet",
        "enable:u8/c m1:u16/c m2:u16/c m3:u16/c m4:u16/c",
    ),
    ("pm", "lowVoltage:f32/cp criticalLowVoltage:f32/cp"),
    (
        "imu_sensors",
        "BMP3XX:u8/r imuPhi:f32/p imuTheta:f32/p imuPsi:f32/p AK8963:u8/r LPS25H:u8/r",
    ),
    (
        "imu_tests",
        "MPU6500:u8/r AK8963:u8/r LPS25H:u8/r imuPhi:f32/p imuTheta:f32/p imuPsi:f32/p",
    ),
    ("syslink", "probe:u8"),
    ("usec", "reset:u8"),
    (
        "colAv",
        "enable:u8/c ellipsoidX:f32/c ellipsoidY:f32/c ellipsoidZ:f32/c bboxMinX:f32 \
        bboxMinY:f32 bboxMinZ:f32 bboxMaxX:f32 bboxMaxY:f32 bboxMaxZ:f32 horizon:f32 \
        maxSpeed:f32 sidestepThrsh:f32 maxPeerLocAge:i32 vorTol:f32 vorIters:i32",
    ),
    ("commander", "enHighLevel:u8/c"),
    (
        "cppm",
        "rateRoll:f32/p ratePitch:f32/p angPitch:f32/p angRoll:f32/p rateYaw:f32/p",
    ),
    ("hlCommander", "vtoff:f32/c vland:f32/c groupmask:u8/c"),
    (
        "flightmode",
        "althold:u8/c poshold:u8/c posSet:u8/c yawMode:u8 stabModeRoll:u8/c \
        stabModePitch:u8/c stabModeYaw:u8/c",
    ),
    (
        "locSrv",
        "enRangeStreamFP32:u8/c enLhAngleStream:u8/c enLhMtchStm:u8/c maxTimeLhMtchStm:u8/c \
        minBsLhMtchStm:u8/c extPosStdDev:f32/c extQuatStdDev:f32/c",
    ),
    ("crtpsrv", "echoDelay:u16"),
    (
        "health",
        "startPropTest:u8/c startBatTest:u8/c propTestThreshold:f32/cp \
        propTestThresholdL:f32/cp propTestPWMRatio:u16/cp batTestPWMRatio:u16/cp",
    ),
    (
        "kalman",
        "maxPos:f32/c maxVel:f32/c resetEstimation:u8/c robustTdoa:u8/c robustTwr:u8/c \
        pNAcc_xy:f32/cp pNAcc_z:f32/cp pNVel:f32/cp pNPos:f32/cp pNAtt:f32/cp mNBaro:f32/cp \
        mNGyro_rollpitch:f32/cp mNGyro_yaw:f32/cp initialX:f32/c initialY:f32/c \
        initialZ:f32/c initialYaw:f32/c dragB_x:f32/cp dragB_y:f32/cp dragB_z:f32/cp \
        cop_x:f32/cp cop_y:f32/cp cop_z:f32/cp",
    ),
    ("led_deck_ctrl", "rgb888:u32"),
    ("memTst", "resetW:u8"),
    ("powerDist", "idleThrust:u32/cp"),
    ("sensfusion6", "kp:f32/cp ki:f32/cp baseZacc:f32"),
    ("sound", "effect:u8/cp neffect:u32/cr freq:u16/c"),
    ("stabilizer", "estimator:u8/c controller:u8/c stop:u8/c"),
    (
        "supervisor",
        "infdmp:u8 prefltTimeout:u16/p landedTimeout:u16/p tmblChckEn:u8/p \
        spinupTimeout:u16/p crashDetectGs:f32/p",
    ),
    ("cpu", "flash:u16/cr id0:u32/cr id1:u32/cr id2:u32/cr"),
    ("tdoaEngine", "logId:u8/c logOthrId:u8/c matchAlgo:u8"),
    (
        "flowdeck",
        "flowdeckPos_x:f32/cp flowdeckPos_y:f32/cp flowdeckPos_z:f32/cp",
    ),
    (
        "lighthouse",
        "method:u8/c bsCalibReset:u8/c systemType:u8/c bsAvailable:u16/cr sweepStd:f32/c \
        sweepStd2:f32/c fwdToEstimator:u8/c enLhRawStream:u8 lh2maxRate:u16",
    ),
    (
        "pid_attitude",
        "roll_kp:f32/p roll_ki:f32/p roll_kd:f32/p roll_kff:f32/p pitch_kp:f32/p \
        pitch_ki:f32/p pitch_kd:f32/p pitch_kff:f32/p yaw_kp:f32/p yaw_ki:f32/p yaw_kd:f32/p \
        yaw_kff:f32/p yawMaxDelta:f32/p attFiltEn:i8/p attFiltCut:f32/p",
    ),
    (
        "pid_rate",
        "roll_kp:f32/p roll_ki:f32/p roll_kd:f32/p roll_kff:f32/p pitch_kp:f32/p \
        pitch_ki:f32/p pitch_kd:f32/p pitch_kff:f32/p yaw_kp:f32/p yaw_ki:f32/p yaw_kd:f32/p \
        yaw_kff:f32/p rateFiltEn:i8/p omxFiltCut:f32/p omyFiltCut:f32/p omzFiltCut:f32/p",
    ),
    (
        "ctrlINDI",
        "thrust_threshold:f32 bound_ctrl_input:f32 g1_p:f32 g1_q:f32 g1_r:f32 g2:f32 \
        ref_err_p:f32 ref_err_q:f32 ref_err_r:f32 ref_rate_p:f32 ref_rate_q:f32 \
        ref_rate_r:f32 act_dyn_p:f32 act_dyn_q:f32 act_dyn_r:f32 filt_cutoff:f32 \
        filt_cutoff_r:f32 outerLoopActive:u8",
    ),
    (
        "ctrlMel",
        "kp_xy:f32/cp kd_xy:f32/cp ki_xy:f32/cp i_range_xy:f32/p kp_z:f32/cp kd_z:f32/cp \
        ki_z:f32/cp i_range_z:f32/p mass:f32/cp massThrust:f32/cp kR_xy:f32/cp kR_z:f32/cp \
        kw_xy:f32/cp kw_z:f32/cp ki_m_xy:f32/cp ki_m_z:f32/cp kd_omega_rp:f32/cp \
        i_range_m_xy:f32/p i_range_m_z:f32/p",
    ),
    (
        "ctrlAtt",
        "tau_xy:f32 zeta_xy:f32 tau_z:f32 zeta_z:f32 tau_rp:f32 mixing_factor:f32 \
        coll_fairness:f32",
    ),
    (
        "posCtrlIndi",
        "K_xi_x:f32 K_xi_y:f32 K_xi_z:f32 K_dxi_x:f32 K_dxi_y:f32 K_dxi_z:f32 pq_clamping:f32",
    ),
    (
        "velCtlPid",
        "vxKp:f32/p vxKi:f32/p vxKd:f32/p vxKFF:f32/p vyKp:f32/p vyKi:f32/p vyKd:f32/p \
        vyKFF:f32/p vzKp:f32/p vzKi:f32/p vzKd:f32/p vzKFF:f32/p",
    ),
    (
        "posCtlPid",
        "xKp:f32/p xKi:f32/p xKd:f32/p xKff:f32/p yKp:f32/p yKi:f32/p yKd:f32/p yKff:f32/p \
        zKp:f32/p zKi:f32/p zKd:f32/p zKff:f32/p thrustBase:u16/p thrustMin:u16/p \
        rLimit:f32/p pLimit:f32/p xVelMax:f32/p yVelMax:f32/p zVelMax:f32/p",
    ),
    (
        "ctrlLee",
        "KR_x:f32 KR_y:f32 KR_z:f32 KI_x:f32 KI_y:f32 KI_z:f32 Kw_x:f32 Kw_y:f32 Kw_z:f32 \
        J_x:f32 J_y:f32 J_z:f32 Kpos_Px:f32 Kpos_Py:f32 Kpos_Pz:f32 Kpos_P_limit:f32 \
        Kpos_Dx:f32 Kpos_Dy:f32 Kpos_Dz:f32 Kpos_D_limit:f32 Kpos_Ix:f32 Kpos_Iy:f32 \
        Kpos_Iz:f32 Kpos_I_limit:f32 mass:f32",
    ),
    (
        "posEstAlt",
        "estAlphaAsl:f32/cp estAlphaZr:f32/cp velFactor:f32/p velZAlpha:f32/p \
        vAccDeadband:f32/cp",
    ),
    (
        "firmware",
        "revision0:u32/cr revision1:u16/cr modified:u8/cr",
    ),
];

/// Boot values other than 0, as the firmware sources initialise them (the cf2 platform
/// defaults); every other parameter boots at 0.
pub const PARAM_DEFAULTS: &[(&str, f64)] = &[
    ("radiotest.channel", 80.0),
    ("radiotest.power", -16.0),
    ("activeMarker.mode", 3.0),
    ("motion.flowStdFixed", 2.0),
    ("ring.effect", 6.0),
    ("ring.solidRed", 20.0),
    ("ring.solidGreen", 20.0),
    ("ring.solidBlue", 20.0),
    ("ring.emptyCharge", 3.1),
    ("ring.fullCharge", 4.2),
    ("ring.fadeTime", 0.5),
    ("loco.fwdToEstimator", 1.0),
    ("tdoa2.stddev", 0.15),
    ("tdoa3.stddev", 0.15),
    ("pm.lowVoltage", 3.2),
    ("pm.criticalLowVoltage", 3.0),
    ("colAv.ellipsoidX", 0.3),
    ("colAv.ellipsoidY", 0.3),
    ("colAv.ellipsoidZ", 0.9),
    ("colAv.horizon", 1.0),
    ("colAv.maxSpeed", 0.5),
    ("colAv.sidestepThrsh", 0.25),
    ("colAv.maxPeerLocAge", 5000.0),
    ("colAv.vorTol", 1e-05),
    ("colAv.vorIters", 100.0),
    ("cppm.rateRoll", 720.0),
    ("cppm.ratePitch", 720.0),
    ("cppm.angPitch", 50.0),
    ("cppm.angRoll", 50.0),
    ("cppm.rateYaw", 400.0),
    ("hlCommander.vtoff", 0.5),
    ("hlCommander.vland", 0.5),
    ("flightmode.yawMode", 2.0),
    ("locSrv.maxTimeLhMtchStm", 25.0),
    ("locSrv.minBsLhMtchStm", 2.0),
    ("locSrv.extPosStdDev", 0.01),
    ("locSrv.extQuatStdDev", 0.0045),
    ("health.propTestThresholdL", 0.01),
    ("kalman.maxPos", 100.0),
    ("kalman.maxVel", 10.0),
    ("kalman.pNAcc_xy", 0.5),
    ("kalman.pNAcc_z", 1.0),
    ("kalman.mNBaro", 2.0),
    ("kalman.mNGyro_rollpitch", 0.1),
    ("kalman.mNGyro_yaw", 0.1),
    ("powerDist.idleThrust", 7000.0),
    ("sensfusion6.kp", 0.8),
    ("sensfusion6.ki", 0.002),
    ("sensfusion6.baseZacc", 1.0),
    ("sound.freq", 4000.0),
    ("supervisor.prefltTimeout", 30000.0),
    ("supervisor.landedTimeout", 3000.0),
    ("supervisor.tmblChckEn", 1.0),
    ("supervisor.spinupTimeout", 2000.0),
    ("lighthouse.sweepStd", 0.0004),
    ("lighthouse.sweepStd2", 0.001),
    ("lighthouse.fwdToEstimator", 1.0),
    ("lighthouse.lh2maxRate", 50.0),
    ("pid_attitude.roll_kp", 6.0),
    ("pid_attitude.roll_ki", 3.0),
    ("pid_attitude.pitch_kp", 6.0),
    ("pid_attitude.pitch_ki", 3.0),
    ("pid_attitude.yaw_kp", 6.0),
    ("pid_attitude.yaw_ki", 1.0),
    ("pid_attitude.yaw_kd", 0.35),
    ("pid_attitude.attFiltCut", 15.0),
    ("pid_rate.roll_kp", 250.0),
    ("pid_rate.roll_ki", 500.0),
    ("pid_rate.roll_kd", 2.5),
    ("pid_rate.pitch_kp", 250.0),
    ("pid_rate.pitch_ki", 500.0),
    ("pid_rate.pitch_kd", 2.5),
    ("pid_rate.yaw_kp", 120.0),
    ("pid_rate.yaw_ki", 16.7),
    ("pid_rate.omxFiltCut", 30.0),
    ("pid_rate.omyFiltCut", 30.0),
    ("pid_rate.omzFiltCut", 30.0),
    ("ctrlINDI.thrust_threshold", 300.0),
    ("ctrlINDI.bound_ctrl_input", 32000.0),
    ("ctrlINDI.outerLoopActive", 1.0),
    ("ctrlMel.kp_xy", 0.4),
    ("ctrlMel.kd_xy", 0.2),
    ("ctrlMel.ki_xy", 0.05),
    ("ctrlMel.i_range_xy", 2.0),
    ("ctrlMel.kp_z", 1.25),
    ("ctrlMel.kd_z", 0.4),
    ("ctrlMel.ki_z", 0.05),
    ("ctrlMel.i_range_z", 0.4),
    ("ctrlMel.mass", 0.029),
    ("ctrlMel.massThrust", 132000.0),
    ("ctrlMel.kR_xy", 70000.0),
    ("ctrlMel.kR_z", 60000.0),
    ("ctrlMel.kw_xy", 20000.0),
    ("ctrlMel.kw_z", 12000.0),
    ("ctrlMel.ki_m_z", 500.0),
    ("ctrlMel.kd_omega_rp", 200.0),
    ("ctrlMel.i_range_m_xy", 1.0),
    ("ctrlMel.i_range_m_z", 1500.0),
    ("ctrlAtt.tau_xy", 0.3),
    ("ctrlAtt.zeta_xy", 0.85),
    ("ctrlAtt.tau_z", 0.3),
    ("ctrlAtt.zeta_z", 0.85),
    ("ctrlAtt.tau_rp", 0.25),
    ("ctrlAtt.mixing_factor", 1.0),
    ("ctrlAtt.coll_fairness", 0.25),
    ("posCtrlIndi.K_xi_x", 1.0),
    ("posCtrlIndi.K_xi_y", 1.0),
    ("posCtrlIndi.K_xi_z", 1.0),
    ("posCtrlIndi.K_dxi_x", 5.0),
    ("posCtrlIndi.K_dxi_y", 5.0),
    ("posCtrlIndi.K_dxi_z", 5.0),
    ("posCtrlIndi.pq_clamping", 10.0),
    ("velCtlPid.vxKp", 25.0),
    ("velCtlPid.vxKi", 1.0),
    ("velCtlPid.vyKp", 25.0),
    ("velCtlPid.vyKi", 1.0),
    ("velCtlPid.vzKp", 3.0),
    ("velCtlPid.vzKi", 1.0),
    ("velCtlPid.vzKd", 1.5),
    ("posCtlPid.xKp", 2.0),
    ("posCtlPid.yKp", 2.0),
    ("posCtlPid.zKp", 2.0),
    ("posCtlPid.zKi", 0.5),
    ("posCtlPid.thrustBase", 38000.0),
    ("posCtlPid.thrustMin", 20000.0),
    ("posCtlPid.rLimit", 20.0),
    ("posCtlPid.pLimit", 20.0),
    ("posCtlPid.xVelMax", 1.0),
    ("posCtlPid.yVelMax", 1.0),
    ("posCtlPid.zVelMax", 1.0),
    ("ctrlLee.KR_x", 0.007),
    ("ctrlLee.KR_y", 0.007),
    ("ctrlLee.KR_z", 0.008),
    ("ctrlLee.KI_x", 0.03),
    ("ctrlLee.KI_y", 0.03),
    ("ctrlLee.KI_z", 0.03),
    ("ctrlLee.Kw_x", 0.00115),
    ("ctrlLee.Kw_y", 0.00115),
    ("ctrlLee.Kw_z", 0.002),
    ("ctrlLee.J_x", 1.657171e-05),
    ("ctrlLee.J_y", 1.6655602e-05),
    ("ctrlLee.J_z", 2.9261652e-05),
    ("ctrlLee.Kpos_Px", 7.0),
    ("ctrlLee.Kpos_Py", 7.0),
    ("ctrlLee.Kpos_Pz", 7.0),
    ("ctrlLee.Kpos_P_limit", 100.0),
    ("ctrlLee.Kpos_Dx", 4.0),
    ("ctrlLee.Kpos_Dy", 4.0),
    ("ctrlLee.Kpos_Dz", 4.0),
    ("ctrlLee.Kpos_D_limit", 100.0),
    ("ctrlLee.Kpos_I_limit", 2.0),
    ("ctrlLee.mass", 0.029),
    ("posEstAlt.estAlphaAsl", 0.9),
    ("posEstAlt.estAlphaZr", 0.9),
    ("posEstAlt.velFactor", 1.0),
    ("posEstAlt.velZAlpha", 0.995),
    ("posEstAlt.vAccDeadband", 0.04),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_parse_and_names_are_unique() {
        for table in [LOG, PARAMS] {
            let all = entries(table);
            let mut seen = std::collections::HashSet::new();
            for e in &all {
                assert!(
                    seen.insert((e.group, e.name)),
                    "{}.{} twice",
                    e.group,
                    e.name
                );
            }
        }
        let params = entries(PARAMS);
        for (full, _) in PARAM_DEFAULTS {
            let (g, n) = full.split_once('.').unwrap();
            assert!(
                params.iter().any(|p| p.group == g && p.name == n),
                "default for unknown {full}"
            );
        }
    }
}
