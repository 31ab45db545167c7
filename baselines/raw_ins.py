"""raw-ins: the free-running INS itself, the number every corrector must improve on."""

import insbench as ib


class RawIns(ib.Method):
    """The free INS positions at the test epochs, unchanged."""

    name = "raw-ins"

    def predict(self, test):
        return ib.Estimate(enu=test.ins.enu[test.ins_index])
