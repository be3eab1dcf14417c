"""A parameter panel generated from a stage's `Params` declarations.

Each field's `Param` metadata (help, unit, min/max/step, choices, live, log) picks the
widget and fills its range, suffix and tooltip, the way Vamp hosts build plugin
parameter panels. A change of a *live* parameter is also emitted, throttled, on
`liveChanged` so the host can re-solve while a slider is dragged.
"""

from __future__ import annotations

import math
from typing import Any

from PyQt6.QtCore import Qt, QTimer, pyqtSignal
from PyQt6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFormLayout, QHBoxLayout,
                             QLabel, QLineEdit, QPushButton, QSlider, QSpinBox, QToolButton,
                             QVBoxLayout,
                             QWidget)

from ..stages import ParamSpec, param_specs

_SLIDER_STEPS = 1000


def _decimals(spec: ParamSpec) -> int:
    m = spec.meta
    if m.step:
        return max(0, min(6, -int(math.floor(math.log10(m.step))) if m.step < 1 else 0))
    span = None if m.min is None or m.max is None else m.max - m.min
    if span and span > 0:
        return max(2, min(6, 3 - int(math.floor(math.log10(span)))))
    return 3


class FloatControl(QWidget):
    """A spin box, plus a slider when the range is known (logarithmic if declared)."""

    valueChanged = pyqtSignal(float)

    def __init__(self, spec: ParamSpec, parent=None) -> None:
        super().__init__(parent)
        m = spec.meta
        self.spec = spec
        self.lo = -1e9 if m.min is None else float(m.min)
        self.hi = 1e9 if m.max is None else float(m.max)
        # a log slider; with a minimum of 0 the first step is 0 and the rest runs
        # logarithmically from hi/1000 (fine control of small noise coefficients)
        self.log = bool(m.log and self.hi > 0 and self.lo >= 0)
        self.log_lo = self.lo if self.lo > 0 else self.hi * 1e-3
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.spin = QDoubleSpinBox(self)
        self.spin.setDecimals(_decimals(spec))
        self.spin.setRange(self.lo, self.hi)
        self.spin.setKeyboardTracking(False)
        if m.step:
            self.spin.setSingleStep(m.step)
        elif m.min is not None and m.max is not None:
            self.spin.setSingleStep((self.hi - self.lo) / 100.0)
        if m.unit:
            self.spin.setSuffix(f" {m.unit}")
        self.slider: QSlider | None = None
        if m.min is not None and m.max is not None and self.hi > self.lo:
            self.slider = QSlider(Qt.Orientation.Horizontal, self)
            self.slider.setRange(0, _SLIDER_STEPS)
            self.slider.setMinimumWidth(90)
            lay.addWidget(self.slider, 3)
            self.slider.valueChanged.connect(self._from_slider)
        lay.addWidget(self.spin, 2)
        self.spin.valueChanged.connect(self._from_spin)
        self._guard = False

    def _to_pos(self, v: float) -> int:
        if self.log:
            if v <= 0.0 and self.lo == 0.0:
                return 0
            lo = self.log_lo
            f = (math.log(max(v, lo)) - math.log(lo)) / (math.log(self.hi) - math.log(lo))
            if self.lo == 0.0:
                f = (1 + f * (_SLIDER_STEPS - 1)) / _SLIDER_STEPS
        else:
            f = (v - self.lo) / (self.hi - self.lo)
        return int(round(min(max(f, 0.0), 1.0) * _SLIDER_STEPS))

    def _from_pos(self, p: int) -> float:
        f = p / _SLIDER_STEPS
        if self.log:
            lo = self.log_lo
            if self.lo == 0.0:
                if p <= 0:
                    return 0.0
                f = (p - 1) / (_SLIDER_STEPS - 1)
            return math.exp(math.log(lo) + f * (math.log(self.hi) - math.log(lo)))
        return self.lo + f * (self.hi - self.lo)

    def _from_slider(self, p: int) -> None:
        if self._guard:
            return
        self._guard = True
        self.spin.setValue(self._from_pos(p))
        self._guard = False
        self.valueChanged.emit(self.spin.value())

    def _from_spin(self, v: float) -> None:
        if not self._guard and self.slider is not None:
            self._guard = True
            self.slider.setValue(self._to_pos(v))
            self._guard = False
        if not self._guard:
            self.valueChanged.emit(v)

    def value(self) -> float:
        return float(self.spin.value())

    def setValue(self, v: float) -> None:
        self._guard = True
        self.spin.setValue(float(v))
        if self.slider is not None:
            self.slider.setValue(self._to_pos(float(v)))
        self._guard = False


def tooltip(spec: ParamSpec) -> str:
    m = spec.meta
    parts = [f"<b>{spec.name}</b>" + (f" ({m.unit})" if m.unit else "")]
    if m.help:
        parts.append(m.help)
    rng = []
    if m.min is not None or m.max is not None:
        rng.append(f"range {m.min if m.min is not None else '−∞'} … {m.max if m.max is not None else '∞'}"
                   + (" (log scale)" if m.log else ""))
    if m.choices:
        rng.append("one of " + ", ".join(map(str, m.choices)))
    rng.append(f"default {spec.default!r}")
    if m.live:
        rng.append("live: re-solves as you change it")
    parts.append("; ".join(rng))
    return "<br>".join(parts)


def split_main(specs: list[ParamSpec]) -> tuple[list[str], list[str]]:
    """(main, advanced) parameter names in declaration order: the fields a stage marks
    `Param(main=True)` come first, the rest are advanced; a stage that marks none has
    every parameter main."""
    main = [s.name for s in specs if s.meta.main]
    if not main:
        return [s.name for s in specs], []
    return main, [s.name for s in specs if not s.meta.main]


class ParamsPanel(QWidget):
    """The generated form for one stage: its main parameters, then "Advanced"."""

    valueChanged = pyqtSignal(str, object)
    liveChanged = pyqtSignal(str, object)

    def __init__(self, stage_cls: type, values: dict[str, Any] | None = None,
                 parent=None, throttle_ms: int = 80) -> None:
        super().__init__(parent)
        self.stage_cls = stage_cls
        self.specs = param_specs(stage_cls.Params)
        self.widgets: dict[str, QWidget] = {}
        outer = QVBoxLayout(self)
        outer.setContentsMargins(0, 0, 0, 0)
        form = QFormLayout()
        form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
        outer.addLayout(form)
        self._pending: dict[str, Any] = {}
        self._throttle = QTimer(self)
        self._throttle.setInterval(throttle_ms)
        self._throttle.timeout.connect(self._flush_live)
        self.main_names, self.advanced_names = split_main(self.specs)
        self.advanced_box: QWidget | None = None
        self.advanced_toggle: QToolButton | None = None
        adv_form = form
        if self.advanced_names:
            # the rest under "Advanced", folded (ParaView's advanced properties)
            self.advanced_toggle = QToolButton()
            self.advanced_toggle.setCheckable(True)
            self.advanced_toggle.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextBesideIcon)
            self.advanced_toggle.setArrowType(Qt.ArrowType.RightArrow)
            self.advanced_toggle.setText(f"Advanced ({len(self.advanced_names)})")
            self.advanced_toggle.setToolTip("The stage's other parameters")
            self.advanced_toggle.setStyleSheet("QToolButton { border: none; font-weight: bold; }")
            self.advanced_toggle.toggled.connect(self.show_advanced)
            self.advanced_box = QWidget()
            adv_form = QFormLayout(self.advanced_box)
            adv_form.setContentsMargins(8, 0, 0, 0)
            adv_form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
        by_name = {s.name: s for s in self.specs}
        for name in self.main_names + self.advanced_names:
            spec = by_name[name]
            w = self._make(spec)
            w.setToolTip(tooltip(spec))
            label = QLabel(spec.name.replace("_", " ") + (" ⚡" if spec.meta.live else ""))
            label.setToolTip(tooltip(spec))
            (form if name in self.main_names else adv_form).addRow(label, w)
            self.widgets[spec.name] = w
        if self.advanced_box is not None:
            outer.addWidget(self.advanced_toggle)
            outer.addWidget(self.advanced_box)
            self.advanced_box.setVisible(False)
        if not self.specs:
            outer.addWidget(QLabel("This stage has no parameters."))
        else:
            reset = QPushButton("Reset to defaults")
            reset.clicked.connect(self.reset)
            outer.addWidget(reset, 0, Qt.AlignmentFlag.AlignRight)
        self.set_values(values or {})

    def show_advanced(self, on: bool = True) -> None:
        """Unfold (or fold) the Advanced parameters."""
        if self.advanced_box is None:
            return
        self.advanced_toggle.blockSignals(True)
        self.advanced_toggle.setChecked(on)
        self.advanced_toggle.blockSignals(False)
        self.advanced_toggle.setArrowType(Qt.ArrowType.DownArrow if on else Qt.ArrowType.RightArrow)
        self.advanced_box.setVisible(on)

    # ---------------------------------------------------------------- widgets
    def _make(self, spec: ParamSpec) -> QWidget:
        m = spec.meta
        t = spec.type
        if m.choices is not None:
            w = QComboBox()
            for c in m.choices:
                w.addItem(str(c), c)
            w.currentIndexChanged.connect(lambda _i, s=spec, w=w: self._changed(s, w.currentData()))
            return w
        if t is bool:
            w = QCheckBox()
            w.toggled.connect(lambda v, s=spec: self._changed(s, bool(v)))
            return w
        if t is int:
            w = QSpinBox()
            w.setRange(int(m.min) if m.min is not None else -2**31 + 1,
                       int(m.max) if m.max is not None else 2**31 - 1)
            if m.step:
                w.setSingleStep(int(m.step))
            if m.unit:
                w.setSuffix(f" {m.unit}")
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda v, s=spec: self._changed(s, int(v)))
            return w
        if t is float:
            w = FloatControl(spec)
            w.valueChanged.connect(lambda v, s=spec: self._changed(s, float(v)))
            return w
        w = QLineEdit()
        w.editingFinished.connect(lambda s=spec, w=w: self._changed(s, w.text()))
        return w

    def _set_widget(self, spec: ParamSpec, value: Any) -> None:
        w = self.widgets[spec.name]
        w.blockSignals(True)
        try:
            if isinstance(w, QComboBox):
                i = w.findData(value)
                w.setCurrentIndex(max(i, 0))
            elif isinstance(w, QCheckBox):
                w.setChecked(bool(value))
            elif isinstance(w, QSpinBox):
                w.setValue(int(value))
            elif isinstance(w, FloatControl):
                w.setValue(float(value))
            elif isinstance(w, QLineEdit):
                w.setText("" if value is None else str(value))
        finally:
            w.blockSignals(False)

    # ------------------------------------------------------------------ values
    def set_values(self, values: dict[str, Any]) -> None:
        for spec in self.specs:
            self._set_widget(spec, values.get(spec.name, spec.default))

    def values(self) -> dict[str, Any]:
        out = {}
        for spec in self.specs:
            w = self.widgets[spec.name]
            if isinstance(w, QComboBox):
                out[spec.name] = w.currentData()
            elif isinstance(w, QCheckBox):
                out[spec.name] = w.isChecked()
            elif isinstance(w, QSpinBox):
                out[spec.name] = int(w.value())
            elif isinstance(w, FloatControl):
                out[spec.name] = w.value()
            else:
                out[spec.name] = w.text()
        return out

    def set_value(self, name: str, value: Any, emit: bool = True) -> None:
        """Set one parameter as if the user had (tests, scripting)."""
        spec = next(s for s in self.specs if s.name == name)
        self._set_widget(spec, value)
        if emit:
            self._changed(spec, self.values()[name])

    def reset(self) -> None:
        for spec in self.specs:
            self.set_value(spec.name, spec.default)

    def _changed(self, spec: ParamSpec, value: Any) -> None:
        try:
            spec.check(value)
        except ValueError as exc:
            self.widgets[spec.name].setToolTip(f"<span style='color:#c33'>{exc}</span><br>" + tooltip(spec))
            return
        self.valueChanged.emit(spec.name, value)
        if spec.meta.live:
            self._pending[spec.name] = value
            if not self._throttle.isActive():
                self._flush_live()  # leading edge now, trailing edge on the timer
                self._throttle.start()

    def _flush_live(self) -> None:
        if not self._pending:
            self._throttle.stop()
            return
        pending, self._pending = self._pending, {}
        for name, value in pending.items():
            self.liveChanged.emit(name, value)
