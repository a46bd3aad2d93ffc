// Remote support that joins late (issue 27, "Done when"): on the twin at --twin-speed 4,
// an observer opened mid-run shows the progress so far and follows the run to its end; one
// opened after the calibration shows the same X Y Z A B C, bound, checklist and log lines as
// the operator's page; one opened after a TCP check shows its verdict; a reload of the
// operator's page mid-run says at which move the run was interrupted and why, and the robot
// does not move until Start over; the day's sessions are listed and the first one opens
// read-only on an observer page.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { rmSync, writeFileSync } from 'node:fs';
import { startBridge, launchBrowser, watchErrors, OUT_DIR, getJson, waitForResult, TOOL_DATA_LINE, TWIN_FAST } from './lib.mjs';

const CALIBRATION_TIMEOUT_MS = 8 * 60 * 1000;
const CHECK_TIMEOUT_MS = 3 * 60 * 1000;
const VIEW = { viewport: { width: 1400, height: 1100 } };

/** What the session panel of a page shows: the result, the checklist, the log. */
async function sessionView(page) {
  return page.evaluate(() => {
    const text = (id) => document.getElementById(id).textContent.trim();
    return {
      result: ['r-x', 'r-y', 'r-z', 'r-a', 'r-b', 'r-c', 'r-bound', 'r-verify', 'tool-data'].map(text),
      checklist: [...document.querySelectorAll('#checklist li')].map((li) => `${li.textContent}:${li.className}`),
      log: [...document.querySelectorAll('#log li')].map((li) => li.textContent),
      status: text('run-status'),
      progress: text('progress-text'),
    };
  });
}

/** The log lines that tell the run (as the operator's page words them). */
function runLines(log) {
  return log
    .map((l) => l.replace(/^\[\d\d:\d\d:\d\d\] /, '')
      .replace(/^the operator started a calibration$/, 'calibration started')
      .replace(/^operator's /, ''))
    .filter((l) => /^(calibration (started|finished|failed)|TCP check of tool \d+: |\$TOOL_DATA\[\d+\] write: )/.test(l));
}

/** Pixels of the live view in the amber of the session's tip marks. */
async function tipPixels(page) {
  return page.evaluate(() => {
    const c = document.getElementById('live-canvas');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (d[i] > 225 && d[i + 1] > 175 && d[i + 1] < 225 && d[i + 2] < 120) n++;
    }
    return n;
  });
}

async function openPage(browser, url, name) {
  const page = await browser.newPage(VIEW);
  const errors = watchErrors(page);
  await page.goto(url);
  await page.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
  return { page, errors, name };
}

test('late observers see the session so far; a reloaded operator page says what was interrupted; earlier sessions open read-only', { timeout: CALIBRATION_TIMEOUT_MS + CHECK_TIMEOUT_MS + 240000 }, async () => {
  // The reference cell: a TCP check needs its camera (the VGA cell's tip is too coarse);
  // a check needs the tool history too.
  const dataDir = path.join(OUT_DIR, 'data-late-join');
  rmSync(dataDir, { recursive: true, force: true });
  const bridge = await startBridge([...TWIN_FAST, '--test-hooks', '--camera-fps', '5', '--data-dir', dataDir]);
  const browser = await launchBrowser();
  const shot = (page, name) => page.screenshot({ path: path.join(OUT_DIR, `late-join-${name}.png`), fullPage: true });
  try {
    const { page: op, errors } = await openPage(browser, `${bridge.url}#token=${bridge.token}`, 'operator');
    await op.locator('#btn-start:enabled').waitFor({ timeout: 30000 });
    await op.fill('#speed', '100');
    await op.click('#btn-start');

    // An observer opened mid-run: the moves done before it came, then the run to its end.
    await op.waitForFunction(() => /move ([4-9]|\d\d)/.test(document.getElementById('run-status').textContent), null, { timeout: 120000 });
    const mid = await openPage(browser, bridge.url, 'mid-run observer');
    await mid.page.waitForFunction(() => /Running: move ([4-9]|\d\d) of about \d+/.test(document.getElementById('run-status').textContent), null, { timeout: 20000 });
    const midView = await sessionView(mid.page);
    console.log(`# mid-run observer on arrival: ${midView.status} | ${midView.progress}`);
    assert.ok(midView.log.some((l) => /session 1 so far, as the bridge recorded it/.test(l)), midView.log.join('\n'));
    assert.ok(midView.checklist.some((c) => c.endsWith(':done')), `stages done before it came: ${midView.checklist}`);
    assert.ok(midView.log.some((l) => /\] the operator started a calibration$/.test(l)), 'the start, with its time');
    await shot(mid.page, 'mid-run-observer');

    const { toolData: line, error } = await waitForResult(op, { timeoutMs: CALIBRATION_TIMEOUT_MS, progressMs: 20000 });
    assert.match(line, TOOL_DATA_LINE, error);
    await mid.page.locator('#tool-data', { hasText: line.trim() }).waitFor({ timeout: 20000 });

    // An observer opened after the run: the operator's result, checklist and log lines.
    const late = await openPage(browser, bridge.url, 'late observer');
    await late.page.locator('#tool-data', { hasText: line.trim() }).waitFor({ timeout: 20000 });
    const [opView, lateView, midEnd] = [await sessionView(op), await sessionView(late.page), await sessionView(mid.page)];
    assert.deepEqual(lateView.result, opView.result, 'X Y Z A B C, bound, check and the $TOOL_DATA line');
    assert.deepEqual(midEnd.result, opView.result);
    assert.deepEqual(lateView.checklist, opView.checklist);
    assert.ok(opView.checklist.length === 7 && opView.checklist.every((c) => c.endsWith(':done')), `${opView.checklist}`);
    assert.deepEqual(runLines(lateView.log), runLines(opView.log), 'the log lines of the run');
    assert.match(lateView.status, /^Finished in \d+ moves/, lateView.status);
    assert.equal(lateView.status, opView.status);
    // The session's detections drawn on the image (amber marks), on both pages.
    const [opTips, lateTips] = [await tipPixels(op), await tipPixels(late.page)];
    console.log(`# amber tip pixels on the live view: operator ${opTips}, late observer ${lateTips}`);
    assert.ok(opTips > 0 && lateTips > 0, `operator ${opTips}, late observer ${lateTips}`);
    console.log(`# operator ${opView.result.slice(0, 6).join(' | ')}; late observer identical; log lines ${runLines(opView.log).length}`);
    await shot(op, 'operator-finished');
    await shot(late.page, 'late-observer');

    // Write the result into tool 1 (observers see the outcome live), then check it.
    await op.fill('#tool-number', '1');
    await op.click('#btn-write');
    await op.locator('#btn-write-confirm:not([disabled])').waitFor({ timeout: 30000 });
    await op.click('#btn-write-confirm');
    await op.locator('#write-outcome.ok', { hasText: 'read back equal' }).waitFor({ timeout: 30000 });
    await late.page.locator('#log li', { hasText: /\$TOOL_DATA\[1\] write: Written/ }).waitFor({ timeout: 10000 });
    await op.locator('#btn-check:not([disabled])').waitFor({ timeout: 30000 });
    // Every status the observer shows from now on (the check's moves pass quickly).
    await late.page.evaluate(() => {
      window.statuses = [];
      const el = document.getElementById('run-status');
      new MutationObserver(() => window.statuses.push(el.textContent)).observe(el, { childList: true, characterData: true, subtree: true });
    });
    await op.click('#btn-check');
    try {
      await op.locator('#check-result', { hasText: /PASSED|FAILED/ }).waitFor({ timeout: CHECK_TIMEOUT_MS });
    } catch (e) {
      await shot(op, 'check-timeout');
      const said = await op.evaluate(() => ['run-status', 'check-result', 'error', 'log'].map((id) => `${id}: ${document.getElementById(id).textContent.slice(-3000)}`).join('\n'));
      throw new Error(`${e.message}\n${said}`);
    }
    const verdict = (await op.locator('#run-status').textContent()).trim();
    assert.match(verdict, /^TCP check of tool 1 (passed|failed) in \d+ moves/, verdict);
    await late.page.locator('#run-status', { hasText: verdict }).waitFor({ timeout: 20000 });
    // The check's progress reached the observer live, move by move.
    const seen = await late.page.evaluate(() => window.statuses);
    const moves = seen.filter((t) => /^Running: move [1-9]/.test(t));
    console.log(`# the late observer followed the check: ${moves.slice(0, 3).join(' / ')} ... (${moves.length} statuses)`);
    assert.ok(moves.length >= 3, seen.join('\n'));
    await late.page.locator('#log li', { hasText: 'the operator started a TCP check of tool 1' }).waitFor({ timeout: 1000 });

    // An observer opened after the check: its verdict, not "Finished in n moves".
    const after = await openPage(browser, bridge.url, 'after-check observer');
    await after.page.locator('#run-status', { hasText: verdict }).waitFor({ timeout: 20000 });
    const afterView = await sessionView(after.page);
    assert.deepEqual(afterView.result, opView.result, 'the calibration result stays beside the verdict');
    assert.deepEqual(runLines(afterView.log), runLines((await sessionView(op)).log));
    const checkText = (await op.locator('#check-result').textContent()).trim();
    await after.page.locator('#check-result', { hasText: checkText.slice(0, 40) }).waitFor({ timeout: 10000 });
    console.log(`# after-check observer: ${afterView.status}`);
    await shot(after.page, 'after-check-observer');

    // Session 2: the operator starts again and reloads the page mid-run.
    await op.locator('#btn-start:enabled').waitFor({ timeout: 30000 });
    await op.click('#btn-start');
    await op.waitForFunction(() => /Running: move [3-9]/.test(document.getElementById('run-status').textContent), null, { timeout: 120000 });
    await op.reload();
    await op.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await op.locator('#run-status', { hasText: /interrupted at move \d+ of about \d+/ }).waitFor({ timeout: 20000 });
    const said = (await op.locator('#run-status').textContent()).trim();
    console.log(`# reloaded operator page: ${said}`);
    assert.match(said, /reloaded or closed/);
    assert.match(said, /nothing moves until you press Start over/);
    const at = Number(/interrupted at move (\d+)/.exec(said)[1]);
    assert.ok(at >= 3, said);
    assert.equal((await op.locator('#btn-start').textContent()).trim(), 'Start over');
    await after.page.locator('#run-status', { hasText: `The operator's run was interrupted at move ${at} of about` }).waitFor({ timeout: 10000 });
    await shot(op, 'operator-reloaded');
    const before = (await getJson(`${bridge.url}test/move-log`)).moves.length;
    await op.waitForTimeout(3000);
    assert.equal((await getJson(`${bridge.url}test/move-log`)).moves.length, before, 'nothing moved before Start over');
    await op.locator('#btn-start:enabled').waitFor({ timeout: 30000 });
    await op.click('#btn-start');
    let moved = before;
    for (let i = 0; i < 120 && moved === before; i++) {
      await op.waitForTimeout(500);
      moved = (await getJson(`${bridge.url}test/move-log`)).moves.length;
    }
    assert.ok(moved > before, `moves after Start over: ${moved - before}`);
    await op.click('#btn-stop');

    // The day's sessions on an observer page; the first opens read-only.
    const support = await openPage(browser, bridge.url, 'support');
    await support.page.locator('#session-list li', { hasText: /^Session 3 \(now\)/ }).waitFor({ timeout: 20000 });
    const list = await support.page.evaluate(() => [...document.querySelectorAll('#session-list li')].map((li) => li.textContent));
    console.log(`# sessions: ${list.join(' / ')}`);
    assert.equal(list.length, 3, list.join('\n'));
    assert.match(list[0], /^Session 1 · .* · TCP check of tool 1: (passed|failed) · \d+ moves/);
    assert.match(list[1], /^Session 2 · .* · calibration interrupted at move \d+ of about \d+: the operator's page was reloaded or closed/);
    assert.match(list[2], /^Session 3 \(now\) · .* · stopped by the operator at move \d+/);
    await support.page.selectOption('#session-pick', '1');
    await support.page.click('#btn-session-open');
    await support.page.locator('#past-session').waitFor({ state: 'visible', timeout: 10000 });
    await support.page.locator('#past-result', { hasText: line.trim() }).waitFor({ timeout: 10000 });
    const rows = await support.page.locator('#past-moves tr').count();
    const pastLog = await support.page.evaluate(() => [...document.querySelectorAll('#past-log li')].map((li) => li.textContent));
    console.log(`# session 1 read-only: ${rows} moves, ${pastLog.length} log lines`);
    assert.ok(rows >= 10, `${rows} moves`);
    assert.ok(pastLog.some((l) => l.includes(`calibration finished: ${line.trim()}`)), pastLog.join('\n'));
    assert.ok(pastLog.some((l) => /TCP check of tool 1: (passed|failed)/.test(l)), pastLog.join('\n'));
    assert.ok(pastLog.some((l) => /\$TOOL_DATA\[1\] write: Written/.test(l)), pastLog.join('\n'));
    await support.page.locator('#past-session').screenshot({ path: path.join(OUT_DIR, 'late-join-past-session.png') });
    await shot(support.page, 'support-sessions');

    for (const e of [errors, mid.errors, late.errors, after.errors, support.errors]) assert.deepEqual(e, []);
  } finally {
    await browser.close();
    await bridge.stop();
    writeFileSync(path.join(OUT_DIR, 'bridge-late-join.log'), bridge.log());
  }
});
