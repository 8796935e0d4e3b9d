"""Latency histograms with fixed buckets (no allocation when recording beyond Python's own
ints), with the summary keys of runtime::histogram::Latency and a .hgrm percentile file."""

MAX_NS = 10_000_000_000
_SUB = 1024  # sub-buckets per power of two: values are kept to 1 part in 1024 (3 digits)
_EXACT = 2 * _SUB  # values below are counted exactly
_SIZE = _EXACT + 24 * _SUB  # MAX_NS < 2**34


class Latency:
    """A histogram of durations in ns, 1 ns .. 10 s."""

    __slots__ = ("name", "counts", "total", "sum_ns", "max_ns", "clamped")

    def __init__(self, name):
        self.name = name
        self.counts = [0] * _SIZE
        self.total = 0
        self.sum_ns = 0
        self.max_ns = 0
        self.clamped = 0

    def record(self, ns):
        if ns > MAX_NS:
            self.clamped += 1
            ns = MAX_NS
        elif ns < 1:
            ns = 1
        if ns < _EXACT:
            self.counts[ns] += 1
        else:
            e = ns.bit_length() - 11
            self.counts[_EXACT + ((e - 1) << 10) + (ns >> e) - _SUB] += 1
        self.total += 1
        self.sum_ns += ns
        if ns > self.max_ns:
            self.max_ns = ns

    @staticmethod
    def _upper(i):
        """Highest value of bucket i, ns."""
        if i < _EXACT:
            return i
        j = i - _EXACT
        e = (j >> 10) + 1
        m = (j & (_SUB - 1)) + _SUB
        return ((m + 1) << e) - 1

    def quantile_ns(self, q):
        if self.total == 0:
            return 0
        want = max(1, int(q * self.total + 0.999999999))
        seen = 0
        for i, c in enumerate(self.counts):
            if c:
                seen += c
                if seen >= want:
                    return min(self._upper(i), self.max_ns)
        return self.max_ns

    def summary(self):
        us = lambda ns: ns / 1000.0
        return {
            "count": self.total,
            "p50_us": us(self.quantile_ns(0.5)),
            "p90_us": us(self.quantile_ns(0.9)),
            "p99_us": us(self.quantile_ns(0.99)),
            "p99_9_us": us(self.quantile_ns(0.999)),
            "p99_99_us": us(self.quantile_ns(0.9999)),
            "max_us": us(self.max_ns),
            "mean_us": us(self.sum_ns / self.total) if self.total else 0.0,
            "clamped": self.clamped,
        }

    def to_hgrm(self):
        """HdrHistogram's percentile text (values in us) at the usual percentiles."""
        lines = [f"{'Value':>12} {'Percentile':>14} {'TotalCount':>10} {'1/(1-Percentile)':>14}", ""]
        qs = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.775, 0.8, 0.825, 0.85,
              0.875, 0.9, 0.95, 0.99, 0.999, 0.9999, 1.0]
        if self.total:
            for q in qs:
                v = self.quantile_ns(q) / 1000.0
                count = int(q * self.total)
                if q < 1.0:
                    lines.append(f"{v:12.3f} {q:2.12f} {count:10d} {1.0 / (1.0 - q):14.2f}")
                else:
                    lines.append(f"{v:12.3f} {q:2.12f} {self.total:10d}")
        mean = self.sum_ns / self.total / 1000.0 if self.total else 0.0
        lines.append(f"#[Mean    = {mean:12.3f}, StdDeviation   = {0.0:12.3f}]")
        lines.append(f"#[Max     = {self.max_ns / 1000.0:12.3f}, Total count    = {self.total:12d}]")
        return "\n".join(lines) + "\n"
