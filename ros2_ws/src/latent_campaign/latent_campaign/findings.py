"""The paper's findings, stated as the paper states them, and the rule that judges each.

One :class:`Finding` per claim of the paper's Section 6 (Tables 3, 4, 5, 6, Figure 3 and the
introduction's data-efficiency claim), with the paper's own number, its table and line in
``shared/paper/000_d96bdc84e13bdaf8.txt``, and a rule.  :func:`judge` applies every rule to a
campaign's analysis and returns one row per finding with this run's number and a verdict:

- ``agrees``: a correlation the paper reports as significant has the same sign **and**
  p < 0.05 here; a non-significant one has p >= 0.05 (and, where the paper states it, the same
  sign); a rank or count finding holds exactly as stated;
- ``same sign but not significant``: the paper's significant correlation has the same sign
  here with p >= 0.05;
- ``disagrees``: anything else (the opposite sign, a different rank, an undefined R because
  the measure is constant over the family, a ratio below the claim);
- ``underpowered``: the family has fewer than 9 models or the labels fewer than 3 seeds (the
  paper's 9 + 9 models x 3 seeds), or, for the data-efficiency claim, the baseline stopped
  before 10x the latent episodes without reaching the target; this run's numbers are still
  shown.

A rank finding ("recall has the largest R") agrees only where the largest R is also
significant (p < 0.05), as the paper's is.

Each correlation finding is also read with its power (:func:`finding_power`): the probability
that this study's test (two-sided Pearson, p < 0.05, at this study's number of models) rejects
if the paper's R were the true correlation, from the Fisher z approximation with Fisher's bias
term (``evaluator.correlation.fisher_z_power``; within 0.02 of the exact power).  Power below
POWER_WANTED (0.8) is called *underpowered* in the power column: such a study can miss the
paper's effect even if the paper were exactly right.  :func:`expected_agreement` sums, over
the findings whose agreement means "same sign and p < 0.05", the probability of that event if
the paper's R were true, and sets it beside the number observed.  The verdicts above are
unchanged by power.

Pure functions over plain dicts: no ROS, no files.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Mapping, Sequence

from scipy import stats

from evaluator.correlation import fisher_z_power, fisher_z_shift

AGREES = 'agrees'
DISAGREES = 'disagrees'
NOT_SIGNIFICANT = 'same sign but not significant'
UNDERPOWERED = 'underpowered'
VERDICTS = (AGREES, DISAGREES, NOT_SIGNIFICANT, UNDERPOWERED)

ALPHA = 0.05
POWER_WANTED = 0.8  # the conventional power of a study designed to detect an effect
PAPER_MODELS_PER_FAMILY = 9
PAPER_SEEDS = 3
PAPER_FILE = 'shared/paper/000_d96bdc84e13bdaf8.txt'
FAMILY_NAME = {'vae': 'VAE', 'infogan': 'GAN'}
MEASURE_NAME = {'dip': 'DiP', 'dir': 'DiR', 'l3_mse': 'L3', 'precision': 'precision',
                'recall': 'recall', 'latent_dim': 'N_alpha', 'beta': 'beta',
                'info_lambda': 'lambda', 'g_loss': 'G loss', 'i_loss': 'I loss',
                'm_loss': 'M loss'}


@dataclass(frozen=True)
class Finding:
    key: str
    text: str
    source: str  # table and line in the paper
    paper: str  # the paper's number(s)
    rule: str  # how this run is judged
    families: tuple[str, ...]  # the families whose size decides 'underpowered'
    judge: Callable[[Mapping[str, Any]], tuple[str, str]]  # analysis -> (this run, verdict)
    paper_r: tuple[tuple[str, float], ...] = ()  # (family, the paper's Pearson R) per family
    kind: str = ''  # 'significant', 'not significant' or 'largest R' for correlation findings
    measure: str = ''  # the measure whose R the paper states


def _finite_count(analysis: Mapping[str, Any], family: str, measure: str) -> int:
    """Models of the family with a finite ``measure``, the five measures and the label: the
    rows behind its Table 3 / 4 cell (report._finite)."""
    n = 0
    for r in analysis.get('models', []):
        vals = [r.get(m, math.nan) for m in (*FIVE, measure, 'label')]
        if r.get('family') == family and all(
                v is not None and math.isfinite(float(v)) for v in vals):
            n += 1
    return n


# --- reading an analysis --------------------------------------------------------------------
def cell(analysis: Mapping[str, Any], family: str, row: str, measure: str) -> float:
    """A cell of Table 3 / 4 (``family_tables``): row 'pearson_r', 'p_value' or 'ard_lambda'."""
    for r in analysis.get('family_tables', {}).get(family, []):
        if r.get('row') == row:
            v = r.get(measure)
            return math.nan if v is None else float(v)
    return math.nan


def ard_row(analysis: Mapping[str, Any], models: str) -> dict[str, float]:
    """Table 6 row ('vae', 'infogan' or 'ALL'): measure -> ARD lambda (NaN for a measure of
    near-zero spread, left out of the fit)."""
    for r in analysis.get('ard_table', []):
        if r.get('models') == models:
            return {k: math.nan if v is None else float(v) for k, v in r.items()
                    if k not in ('models', 'n_models', 'near_zero_spread')}
    return {}


def _fmt_r(r: float, p: float) -> str:
    if not math.isfinite(r):
        return 'R undefined (the measure or the label is constant over the family)'
    return f'R = {r:+.3f}, p = {p:.3g}'


# --- rules -----------------------------------------------------------------------------------
def significant_correlation(family: str, measure: str, sign: int) -> Callable:
    """The paper reports R of this sign with p < 0.05."""
    def judge(a):
        r, p = cell(a, family, 'pearson_r', measure), cell(a, family, 'p_value', measure)
        text = _fmt_r(r, p)
        if not math.isfinite(r) or r * sign <= 0:
            return text, DISAGREES
        return text, AGREES if p < ALPHA else NOT_SIGNIFICANT
    # what the finding is about (the faithful-EM check reads it)
    judge.correlation = (family, measure, sign)  # type: ignore[attr-defined]
    return judge


def no_significant_correlation(families: Sequence[str], measure: str,
                               sign: int | None = None) -> Callable:
    """The paper reports p >= 0.05 in each family (and R of ``sign`` when given)."""
    def judge(a):
        parts, ok = [], True
        for f in families:
            r, p = cell(a, f, 'pearson_r', measure), cell(a, f, 'p_value', measure)
            parts.append(f'{FAMILY_NAME[f]}: {_fmt_r(r, p)}')
            if not math.isfinite(r):
                ok = False
            elif p < ALPHA or (sign is not None and r * sign <= 0):
                ok = False
        return '; '.join(parts), AGREES if ok else DISAGREES
    return judge


def _ranked(values: Mapping[str, float], reverse: bool) -> list[str]:
    finite = {k: v for k, v in values.items() if math.isfinite(v)}
    return sorted(finite, key=finite.__getitem__, reverse=reverse)


def largest_pearson(family: str, measure: str, measures: Sequence[str]) -> Callable:
    """``measure`` has the largest Pearson R of the family's five measures, and that R is
    significant (p < 0.05; the paper's is, p < 0.001)."""
    def judge(a):
        rs = {m: cell(a, family, 'pearson_r', m) for m in measures}
        order = _ranked(rs, reverse=True)
        top = order[0] if order else None
        p = cell(a, family, 'p_value', measure)
        own = (f'{rs[measure]:+.3f} (p = {p:.3g})' if math.isfinite(rs[measure]) else
               'undefined (constant over the family)')
        text = (f'largest R: {MEASURE_NAME.get(top, top)} ({rs[top]:+.3f}); '
                f'R({MEASURE_NAME[measure]}) = {own}' if top else 'R undefined')
        if top != measure:
            return text, DISAGREES
        return text, AGREES if p < ALPHA else NOT_SIGNIFICANT
    return judge


def smallest_lambdas(lambdas_of: Callable[[Mapping[str, Any]], Mapping[str, float]],
                     wanted: Sequence[str]) -> Callable:
    """The ``len(wanted)`` smallest ARD lambdas are exactly ``wanted`` (lower = more relevant)."""
    def judge(a):
        lam = lambdas_of(a)
        order = _ranked(lam, reverse=False)
        top = order[:len(wanted)]
        text = 'smallest lambda: ' + ', '.join(
            f'{MEASURE_NAME.get(m, m)} ({lam[m]:.3g})' for m in top) if top else 'no ARD fit'
        out = [MEASURE_NAME.get(m, m) for m in wanted if m in lam and not math.isfinite(lam[m])]
        if out:
            text += f'; {", ".join(out)}: near-zero spread, not in the ARD fit'
        return text, AGREES if top and set(top) == set(wanted) else DISAGREES
    return judge


def vaes_below_gans_on_l3(a):
    rows = a.get('models', [])
    vae = [r['l3_mse'] for r in rows if r['family'] == 'vae' and math.isfinite(r['l3_mse'])]
    gan = [r['l3_mse'] for r in rows if r['family'] == 'infogan' and math.isfinite(r['l3_mse'])]
    if not vae or not gan:
        return 'n/a (a family has no L3)', DISAGREES
    below = sum(v < min(gan) for v in vae)
    return (f'{below} of {len(vae)} VAEs below every GAN',
            AGREES if below >= len(vae) - 1 else DISAGREES)


def best_policies_from_vaes(a):
    """Figure 3: the best two labels are VAEs with N_alpha in {3, 6} and beta below the VAE
    median (the paper: VAE6 and VAE9, 'latent size 3 and 6, and low beta')."""
    rows = [r for r in a.get('models', []) if math.isfinite(r.get('label', math.nan))]
    if len(rows) < 2:
        return 'n/a', DISAGREES
    vae_beta = sorted(r['beta'] for r in rows if r['family'] == 'vae'
                      and math.isfinite(r['beta']))
    median = vae_beta[len(vae_beta) // 2] if vae_beta else math.nan
    best = sorted(rows, key=lambda r: r['label'], reverse=True)[:2]
    ok = all(r['family'] == 'vae' and r['latent_dim'] in (3, 6) and r['beta'] <= median
             for r in best)
    text = '; '.join(f"{r['model_id']} (N_alpha {r['latent_dim']}, beta {r['beta']:.3g}, "
                     f"label {r['label']:.3f})" for r in best) + f'; VAE median beta {median:.3g}'
    return text, AGREES if ok else DISAGREES


def data_efficiency(a):
    de = a.get('data_efficiency', {})
    ratio, bound = de.get('ratio'), de.get('ratio_at_least')
    if ratio is None and bound is None:
        if de.get('best_latent_model') and 'baseline_episodes' not in de:
            return 'n/a (no baseline run)', UNDERPOWERED
        return 'n/a (no latent model reached the reward target)', DISAGREES
    # against the strongest of the baseline kinds (v1: the only one, 'white', named nowhere)
    kind = de.get('baseline_kind', 'white')
    named = '' if kind == 'white' else f'{kind} '
    if ratio is not None:
        return (f'{ratio:.1f}x fewer episodes to the target' +
                (f' than the {named}baseline' if named else ''),
                AGREES if ratio >= 10 else DISAGREES)
    text = (f'at least {bound:.1f}x (the {named}baseline never reached the target in '
            f"{de.get('baseline_episodes')} episodes)")
    # A baseline that stopped before 10x the latent episodes cannot show the claim either way.
    return text, AGREES if bound >= 10 else UNDERPOWERED


FIVE = ('dip', 'dir', 'l3_mse', 'precision', 'recall')


def _line(n: int) -> str:
    return f'{PAPER_FILE}:{n}'


FINDINGS: tuple[Finding, ...] = (
    Finding('recall_strongest_pearson_vae', 'VAE: recall has the largest Pearson R',
            f'Table 3 ({_line(519)})', 'R(recall) = 0.969 (largest), p < 0.001',
            'largest R of the five measures', ('vae',),
            largest_pearson('vae', 'recall', FIVE),
            paper_r=(('vae', 0.969),), kind='largest R', measure='recall'),
    Finding('recall_strongest_pearson_gan', 'GAN: recall has the largest Pearson R',
            f'Table 4 ({_line(549)})', 'R(recall) = 0.948 (largest), p < 0.001',
            'largest R of the five measures', ('infogan',),
            largest_pearson('infogan', 'recall', FIVE),
            paper_r=(('infogan', 0.948),), kind='largest R', measure='recall'),
    Finding('recall_smallest_ard_vae', 'VAE: recall has the smallest ARD lambda (Table 6)',
            f'Table 6 ({_line(657)})', 'lambda(recall) = 35.6 (smallest)',
            'smallest lambda of the five measures', ('vae',),
            smallest_lambdas(lambda a: ard_row(a, 'vae'), ('recall',))),
    Finding('recall_smallest_ard_gan', 'GAN: recall has the smallest ARD lambda (Table 6)',
            f'Table 6 ({_line(663)})', 'lambda(recall) = 26.6 (smallest)',
            'smallest lambda of the five measures', ('infogan',),
            smallest_lambdas(lambda a: ard_row(a, 'infogan'), ('recall',))),
    Finding('recall_smallest_ard_all', 'all models: recall has the smallest ARD lambda',
            f'Table 6 ({_line(670)})', 'lambda(recall) = 34.5 (smallest)',
            'smallest lambda of the five measures', ('vae', 'infogan'),
            smallest_lambdas(lambda a: ard_row(a, 'ALL'), ('recall',))),
    Finding('dir_recall_smallest_ard_gan',
            'GAN: DiR and recall have the two smallest ARD lambdas of the five measures',
            f'Table 4 ({_line(560)})', 'lambda: DiR 57.1, recall 115 (the two smallest)',
            'the two smallest lambdas of the five measures (Table 4 fit)', ('infogan',),
            smallest_lambdas(lambda a: {m: cell(a, 'infogan', 'ard_lambda', m) for m in FIVE},
                             ('dir', 'recall'))),
    Finding('vae_precision_positive', 'VAE: precision positively correlated',
            f'Table 3 ({_line(519)})', 'R = 0.776, p = 0.014', 'R > 0 and p < 0.05', ('vae',),
            significant_correlation('vae', 'precision', +1),
            paper_r=(('vae', 0.776),), kind='significant', measure='precision'),
    Finding('vae_dir_positive', 'VAE: DiR positively correlated', f'Table 3 ({_line(517)})',
            'R = 0.668, p = 0.049', 'R > 0 and p < 0.05', ('vae',),
            significant_correlation('vae', 'dir', +1),
            paper_r=(('vae', 0.668),), kind='significant', measure='dir'),
    Finding('vae_beta_negative', 'VAE: beta negatively correlated', f'Table 3 ({_line(520)})',
            'R = -0.791, p = 0.011', 'R < 0 and p < 0.05', ('vae',),
            significant_correlation('vae', 'beta', -1),
            paper_r=(('vae', -0.791),), kind='significant', measure='beta'),
    Finding('gan_precision_negative', 'GAN: precision negatively correlated',
            f'Table 4 ({_line(549)})', 'R = -0.801, p = 0.009', 'R < 0 and p < 0.05',
            ('infogan',), significant_correlation('infogan', 'precision', -1),
            paper_r=(('infogan', -0.801),), kind='significant', measure='precision'),
    Finding('gan_dir_positive', 'GAN: DiR positively correlated', f'Table 4 ({_line(547)})',
            'R = 0.781, p = 0.013', 'R > 0 and p < 0.05', ('infogan',),
            significant_correlation('infogan', 'dir', +1),
            paper_r=(('infogan', 0.781),), kind='significant', measure='dir'),
    Finding('gan_latent_dim_positive', 'GAN: N_alpha positively correlated',
            f'Table 4 ({_line(549)})', 'R = 0.823, p = 0.006', 'R > 0 and p < 0.05',
            ('infogan',), significant_correlation('infogan', 'latent_dim', +1),
            paper_r=(('infogan', 0.823),), kind='significant', measure='latent_dim'),
    Finding('gan_g_loss_negative', 'GAN: G loss negatively correlated',
            f'Table 4 ({_line(571)})', 'R = -0.672, p = 0.048', 'R < 0 and p < 0.05',
            ('infogan',), significant_correlation('infogan', 'g_loss', -1),
            paper_r=(('infogan', -0.672),), kind='significant', measure='g_loss'),
    Finding('gan_i_loss_positive', 'GAN: I loss positively correlated',
            f'Table 4 ({_line(572)})', 'R = 0.698, p = 0.036', 'R > 0 and p < 0.05',
            ('infogan',), significant_correlation('infogan', 'i_loss', +1),
            paper_r=(('infogan', 0.698),), kind='significant', measure='i_loss'),
    Finding('dip_not_significant', 'DiP not significantly correlated in either family',
            f'Tables 3-4 ({_line(523)}, {_line(554)})', 'VAE p = 0.088, GAN p = 0.293',
            'p >= 0.05 in both families', ('vae', 'infogan'),
            no_significant_correlation(('vae', 'infogan'), 'dip'),
            paper_r=(('vae', 0.600), ('infogan', 0.395)), kind='not significant', measure='dip'),
    Finding('l3_not_significant', 'L3 not significant and negative in both families',
            f'Tables 3-4 ({_line(518)}, {_line(548)})',
            'VAE R = -0.100 (p = 0.797), GAN R = -0.639 (p = 0.064)',
            'p >= 0.05 and R < 0 in both families', ('vae', 'infogan'),
            no_significant_correlation(('vae', 'infogan'), 'l3_mse', sign=-1),
            paper_r=(('vae', -0.100), ('infogan', -0.639)), kind='not significant',
            measure='l3_mse'),
    Finding('vaes_below_gans_l3', 'L3: all VAEs but one below every GAN',
            f'Table 5 ({_line(598)})', 'all VAEs except VAE3', 'at most one VAE not below',
            ('vae', 'infogan'), vaes_below_gans_on_l3),
    Finding('best_policies_vae', 'best policies from VAEs with N_alpha 3 and 6 and low beta',
            f'Figure 3 ({_line(493)})', 'VAE6 and VAE9 best',
            'the two best labels are VAEs with N_alpha in {3, 6} and beta <= VAE median',
            ('vae', 'infogan'), best_policies_from_vaes),
    Finding('data_efficiency', 'latent EM at least an order of magnitude more data-efficient '
            'than direct search', f'Section 1 ({_line(134)})', '>= 10x',
            'episodes to the reward target, baseline / best latent model >= 10',
            (), data_efficiency),
)


def _agree_probability(f: Finding, family: str, r: float, n: int) -> float:
    """P(this family's part of ``f`` agrees | the paper's R true), Fisher z."""
    if f.kind in ('significant', 'largest R'):
        # same sign and p < 0.05 (for 'largest R' an upper bound: the rank must hold too)
        return fisher_z_power(r, n, ALPHA, same_sign=True)
    shift, crit = fisher_z_shift(r, n), float(stats.norm.ppf(1 - ALPHA / 2))
    if not math.isfinite(shift):
        return math.nan
    # not significant: |z| below the critical value (and, with a stated sign, of that sign)
    if f.key == 'l3_not_significant':  # p >= 0.05 and R of the paper's (negative) sign
        return float(stats.norm.cdf(crit - shift) - stats.norm.cdf(-shift))
    return float(stats.norm.cdf(crit - shift) - stats.norm.cdf(-crit - shift))


def finding_power(f: Finding, analysis: Mapping[str, Any]) -> dict[str, Any]:
    """Power of a correlation finding at this study's n if the paper's R were true.

    ``power``: P(two-sided p < 0.05) per family (Fisher z); ``p_agree``: the probability that
    the finding agrees (same sign and p < 0.05; for a not-significant finding p >= 0.05 in
    every family, with the stated sign; for a rank finding an upper bound, significance
    only); ``power_text`` for the report, 'underpowered' where a needed rejection has power
    below POWER_WANTED.  Empty for findings without a paper R."""
    if not f.paper_r:
        return {}
    per = {}
    p_agree = 1.0
    for fam, r in f.paper_r:
        n = _finite_count(analysis, fam, f.measure)
        per[fam] = {'paper_r': r, 'n': n, 'power': fisher_z_power(r, n, ALPHA)}
        p_agree *= _agree_probability(f, fam, r, n)
    if f.kind == 'not significant':
        text = ', '.join(f"{FAMILY_NAME[k]} {v['power']:.2f} (n {v['n']})"
                         for k, v in per.items())
        text += (f"; agreement needs p >= 0.05: probability {p_agree:.2f} if the paper's R "
                 'were true')
    else:
        (v,) = per.values()
        text = f"{v['power']:.2f} (n {v['n']})" if math.isfinite(v['power']) else 'n/a'
        if math.isfinite(v['power']) and v['power'] < POWER_WANTED:
            text += ': underpowered'
        if f.kind == 'largest R':
            text += ' (significance only; the rank must hold too)'
    out: dict[str, Any] = {'power_by_family': per, 'p_agree': p_agree, 'power_text': text}
    if len(per) == 1:
        out['power'] = next(iter(per.values()))['power']
    return out


def expected_agreement(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Over the judged rows of the findings whose agreement means 'same sign and p < 0.05'
    (kind 'significant'): the expected number of agreements if the paper's R were exactly
    true (the sum of their same-sign powers), the number observed, and how many are
    underpowered (power < POWER_WANTED)."""
    kinds = {f.key: f.kind for f in FINDINGS}
    sig = [r for r in rows if kinds.get(r['key']) == 'significant' and 'p_agree' in r]
    return {'findings': len(sig),
            'expected_if_paper_true': float(sum(r['p_agree'] for r in sig)),
            'observed': sum(r['verdict'] == AGREES for r in sig),
            'underpowered': sum(r['power'] < POWER_WANTED for r in sig
                                if math.isfinite(r.get('power', math.nan))),
            'power_range': [float(min(r['power'] for r in sig)),
                            float(max(r['power'] for r in sig))] if sig else [],
            'method': 'Fisher z: atanh(R) ~ N(atanh(r) + r/(2(n - 1)), 1/(n - 3)), r the '
                      "paper's R; two-sided p < 0.05; "
                      'the expected count sums P(same sign and p < 0.05)'}


def power(analysis: Mapping[str, Any]) -> dict[str, Any]:
    """Models per family and the fewest seeds behind any label (both printed above the table)."""
    rows = analysis.get('models', [])
    counts = {f: sum(r['family'] == f for r in rows) for f in FAMILY_NAME}
    seeds = [len(r.get('label_per_seed', [])) for r in rows]
    return {'models': counts, 'min_seeds': min(seeds) if seeds else 0}


def judge(analysis: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per finding: finding, source, paper, rule, this_run, verdict."""
    pw = power(analysis)
    out = []
    for f in FINDINGS:
        this_run, verdict = f.judge(analysis)
        short = [FAMILY_NAME[fam] for fam in f.families
                 if pw['models'].get(fam, 0) < PAPER_MODELS_PER_FAMILY]
        if f.families and (short or pw['min_seeds'] < PAPER_SEEDS):
            why = []
            if short:
                why.append(f'{"/".join(short)} family below {PAPER_MODELS_PER_FAMILY} models')
            if pw['min_seeds'] < PAPER_SEEDS:
                why.append(f'{pw["min_seeds"]} seed(s) < {PAPER_SEEDS}')
            this_run = f'{this_run} [{"; ".join(why)}]'
            verdict = UNDERPOWERED
        row = {'key': f.key, 'finding': f.text, 'source': f.source, 'paper': f.paper,
               'rule': f.rule, 'this_run': this_run, 'verdict': verdict}
        row.update(finding_power(f, analysis))
        out.append(row)
    return out
