"""A thin ctypes layer over Vector SIL Kit's C API (``silkit/capi/*.h`` of SIL Kit 5), in the
way FMPy wraps an FMU: the structures and the functions this project calls, declared here
from the public headers, and `check`, which turns a return code into one line.

`load` opens ``libSilKit.so`` where `install` says it is (``$RBS_SILKIT``, the cache, or an
installed ``silkit-py``). Nothing here starts a thread or holds a state: the participants
and their services are in `participant`.
"""

from __future__ import annotations

import ctypes as C
import functools
from pathlib import Path

from cosim.errors import SimulationError

u8, u16, u32, u64, i8, i16, i32 = (
    C.c_uint8,
    C.c_uint16,
    C.c_uint32,
    C.c_uint64,
    C.c_int8,
    C.c_int16,
    C.c_int32,
)
P = C.c_void_p  # every opaque handle: participant, controller, service


def struct_id(service: int, datatype: int, version: int) -> int:
    """A structure's header id (``SK_ID_MAKE``): 'S', 'K', service, datatype, version."""
    return (83 << 56) | (75 << 48) | (service << 40) | (datatype << 32) | (version << 24)


# Services (``SK_ID_SERVICE_*``).
_CAN, _DATA, _PARTICIPANT = 1, 5, 7


class StructHeader(C.Structure):
    _fields_ = [("version", u64), ("reserved", u64 * 3)]


class ByteVector(C.Structure):
    _fields_ = [("data", C.POINTER(u8)), ("size", C.c_size_t)]


class CanFrame(C.Structure):
    ID = struct_id(_CAN, 1, 1)
    _fields_ = [
        ("header", StructHeader),
        ("id", u32),
        ("flags", u32),
        ("dlc", u16),
        ("sdt", u8),
        ("vcid", u8),
        ("af", u32),
        ("data", ByteVector),
    ]


class CanFrameEvent(C.Structure):
    ID = struct_id(_CAN, 3, 1)
    _fields_ = [
        ("header", StructHeader),
        ("timestamp", u64),
        ("frame", C.POINTER(CanFrame)),
        ("direction", u8),
        ("user_context", P),
    ]


class Label(C.Structure):
    _fields_ = [("key", C.c_char_p), ("value", C.c_char_p), ("kind", u32)]


class LabelList(C.Structure):
    _fields_ = [("count", C.c_size_t), ("labels", C.POINTER(Label))]


class DataSpec(C.Structure):
    ID = struct_id(_DATA, 2, 1)
    _fields_ = [
        ("header", StructHeader),
        ("topic", C.c_char_p),
        ("media_type", C.c_char_p),
        ("labels", LabelList),
    ]


class DataMessageEvent(C.Structure):
    ID = struct_id(_DATA, 1, 1)
    _fields_ = [("header", StructHeader), ("timestamp", u64), ("data", ByteVector)]


class ParticipantStatus(C.Structure):
    ID = struct_id(_PARTICIPANT, 1, 1)
    _fields_ = [
        ("header", StructHeader),
        ("participant_name", C.c_char_p),
        ("state", i16),
        ("enter_reason", C.c_char_p),
        ("enter_time", u64),
        ("refresh_time", u64),
    ]


class StringList(C.Structure):
    _fields_ = [("count", C.c_size_t), ("strings", C.POINTER(C.c_char_p))]


class WorkflowConfiguration(C.Structure):
    ID = struct_id(_PARTICIPANT, 3, 3)
    _fields_ = [("header", StructHeader), ("required", C.POINTER(StringList))]


class LifecycleConfiguration(C.Structure):
    ID = struct_id(_PARTICIPANT, 2, 1)
    _fields_ = [("header", StructHeader), ("operation_mode", i8)]


class ConnectionInformation(C.Structure):
    _fields_ = [("header", StructHeader), ("participant_name", C.c_char_p)]


def make(cls):
    """A zeroed structure with its header id set (``SilKit_Struct_Init``)."""
    value = cls()
    value.header.version = cls.ID
    return value


# Constants.
COORDINATED, AUTONOMOUS = 10, 20  # SilKit_OperationMode
SEND, RECEIVE = 1, 2  # SilKit_Direction
FLAG_IDE, FLAG_RTR = 1 << 9, 1 << 4  # SilKit_CanFrameFlag
STATES = {
    0: "Invalid",
    10: "ServicesCreated",
    20: "CommunicationInitializing",
    30: "CommunicationInitialized",
    40: "ReadyToRun",
    50: "Running",
    60: "Paused",
    70: "Stopping",
    80: "Stopped",
    90: "Error",
    100: "ShuttingDown",
    110: "Shutdown",
    120: "Aborting",
}
RUNNING, STOPPED, ERROR, SHUTDOWN, ABORTING = 50, 80, 90, 110, 120

# Handlers (``*_t`` callbacks).
CanFrameHandler = C.CFUNCTYPE(None, P, P, C.POINTER(CanFrameEvent))
StepHandler = C.CFUNCTYPE(None, P, P, u64, u64)
LifecycleHandler = C.CFUNCTYPE(None, P, P)  # communication ready, starting, stop, shutdown
AbortHandler = C.CFUNCTYPE(None, P, P, i16)
DataHandler = C.CFUNCTYPE(None, P, P, C.POINTER(DataMessageEvent))
SystemStateHandler = C.CFUNCTYPE(None, P, P, i16)
StatusHandler = C.CFUNCTYPE(None, P, P, C.c_char_p, C.POINTER(ParticipantStatus))
ConnectionHandler = C.CFUNCTYPE(None, P, P, C.POINTER(ConnectionInformation))
RegistryHandler = C.CFUNCTYPE(None, P, P)

_out = C.POINTER(P)
#: name: argument types (every function returns a SilKit_ReturnCode).
_FUNCTIONS = {
    "SilKit_ReturnCodeToString": [C.POINTER(C.c_char_p), i32],
    "SilKit_ParticipantConfiguration_FromString": [_out, C.c_char_p],
    "SilKit_ParticipantConfiguration_FromFile": [_out, C.c_char_p],
    "SilKit_ParticipantConfiguration_Destroy": [P],
    "SilKit_Participant_Create": [_out, P, C.c_char_p, C.c_char_p],
    "SilKit_Participant_Destroy": [P],
    "SilKit_CanController_Create": [_out, P, C.c_char_p, C.c_char_p],
    "SilKit_CanController_Start": [P],
    "SilKit_CanController_SetBaudRate": [P, u32, u32, u32],
    "SilKit_CanController_SendFrame": [P, C.POINTER(CanFrame), P],
    "SilKit_CanController_AddFrameHandler": [P, P, CanFrameHandler, u8, C.POINTER(u64)],
    "SilKit_DataPublisher_Create": [_out, P, C.c_char_p, C.POINTER(DataSpec), u8],
    "SilKit_DataPublisher_Publish": [P, C.POINTER(ByteVector)],
    "SilKit_DataSubscriber_Create": [_out, P, C.c_char_p, C.POINTER(DataSpec), P, DataHandler],
    "SilKit_LifecycleService_Create": [_out, P, C.POINTER(LifecycleConfiguration)],
    "SilKit_LifecycleService_SetCommunicationReadyHandler": [P, P, LifecycleHandler],
    "SilKit_LifecycleService_SetStopHandler": [P, P, LifecycleHandler],
    "SilKit_LifecycleService_SetShutdownHandler": [P, P, LifecycleHandler],
    "SilKit_LifecycleService_SetAbortHandler": [P, P, AbortHandler],
    "SilKit_LifecycleService_StartLifecycle": [P],
    "SilKit_LifecycleService_WaitForLifecycleToComplete": [P, C.POINTER(i16)],
    "SilKit_LifecycleService_ReportError": [P, C.c_char_p],
    "SilKit_LifecycleService_Stop": [P, C.c_char_p],
    "SilKit_LifecycleService_State": [C.POINTER(i16), P],
    "SilKit_TimeSyncService_Create": [_out, P],
    "SilKit_TimeSyncService_SetSimulationStepHandler": [P, P, StepHandler, u64],
    "SilKit_SystemMonitor_Create": [_out, P],
    "SilKit_SystemMonitor_AddSystemStateHandler": [P, P, SystemStateHandler, C.POINTER(u64)],
    "SilKit_SystemMonitor_AddParticipantStatusHandler": [P, P, StatusHandler, C.POINTER(u64)],
    "SilKit_SystemMonitor_SetParticipantDisconnectedHandler": [P, P, ConnectionHandler],
    "SilKit_Experimental_SystemController_Create": [_out, P],
    "SilKit_Experimental_SystemController_SetWorkflowConfiguration": [
        P,
        C.POINTER(WorkflowConfiguration),
    ],
    "SilKit_Experimental_SystemController_AbortSimulation": [P],
    "SilKit_Vendor_Vector_SilKitRegistry_Create": [_out, P],
    "SilKit_Vendor_Vector_SilKitRegistry_StartListening": [P, C.c_char_p, C.POINTER(C.c_char_p)],
    "SilKit_Vendor_Vector_SilKitRegistry_Destroy": [P],
    "SilKit_Vendor_Vector_SilKitRegistry_SetAllDisconnectedHandler": [P, P, RegistryHandler],
}


class Library:
    """``libSilKit.so``, its functions declared; ``lib.Participant_Create(...)`` calls
    ``SilKit_Participant_Create`` and raises `SimulationError` on a code other than success."""

    def __init__(self, path: Path):
        try:
            self.dll = C.CDLL(str(path))
        except OSError as exc:
            raise SimulationError(f"cannot load SIL Kit from {path}: {exc}") from None
        self.path = path
        self.dll.SilKit_GetLastErrorString.restype = C.c_char_p
        self.dll.SilKit_GetLastErrorString.argtypes = []
        for name, argtypes in _FUNCTIONS.items():
            fn = getattr(self.dll, name)
            fn.restype, fn.argtypes = i32, argtypes

    def __getattr__(self, name: str):
        fn = getattr(self.dll, f"SilKit_{name}")

        def call(*args):
            rc = fn(*args)
            if rc:
                raise SimulationError(f"SIL Kit {name}: {self.error(rc)}")

        call.__name__ = name
        setattr(self, name, call)
        return call

    def error(self, rc: int) -> str:
        """The library's last error, or the code's name."""
        text = self.dll.SilKit_GetLastErrorString()
        if text:
            return text.decode(errors="replace").strip()
        name = C.c_char_p()
        self.dll.SilKit_ReturnCodeToString(C.byref(name), rc)
        return (name.value or b"error %d" % rc).decode()


def handle() -> P:
    """An empty handle to pass as an out-parameter."""
    return P()


@functools.cache
def load(path: Path) -> Library:
    """The library at ``path``, loaded once per process."""
    return Library(path)
