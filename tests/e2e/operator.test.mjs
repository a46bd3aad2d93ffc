// The operator screen of issue 17 on the bridge's twin: buttons that only do what is
// safe in each state (1), a run lost with the bridge says so after the reconnect (2),
// Start refused with the reason when the controller or the camera is missing (3), a
// second operator tab told who is in control, with one move number everywhere (8).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { startBridge, launchBrowser, watchErrors, OUT_DIR } from './lib.mjs';

/** Opens the operator's page and waits until it is connected. */
async function openOperator(browser, bridge, viewport = { width: 1280, height: 800 }) {
  const page = await browser.newPage({ viewport });
  const errors = watchErrors(page);
  await page.goto(`${bridge.url}#token=${bridge.token}`);
  await page.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
  return { page, errors };
}

/** The move number in the run status ("Running: move 8 of about 39 ..."), or -1. */
async function runMove(page) {
  const text = await page.locator('#run-status').textContent();
  const m = /move (\d+)/.exec(text);
  return m ? Number(m[1]) : -1;
}

/** Waits until the page shows that the run is at move `n` or later (in the run status,
 * or in the progress line of pages before issue 17, so the test fails there on what it
 * checks and not on a missing element). */
async function untilMove(page, n, timeout = 90000) {
  await page.waitForFunction((n) => {
    const m = /(?:Running: move|moves done) (\d+)/.exec(document.body.innerText);
    return m && Number(m[1]) >= n;
  }, n, { timeout });
}

/** Lines of the page's log that match `re`. */
async function logLines(page, re) {
  const lines = await page.locator('#log li').allTextContents();
  return lines.filter((l) => re.test(l));
}

test('buttons follow the run: restart asks first, Resume only when paused, STOP is not an error', { timeout: 240000 }, async () => {
  const bridge = await startBridge(['--test-hooks', '--camera-fps', '5']);
  const browser = await launchBrowser();
  try {
    const { page, errors } = await openOperator(browser, bridge);
    await page.locator('#btn-start:enabled').waitFor({ timeout: 20000 });
    assert.ok(await page.locator('#btn-resume').isHidden(), 'no Resume before a run');
    await page.fill('#speed', '100');
    await page.click('#btn-start');
    await untilMove(page, 2);
    assert.ok(await page.locator('#btn-resume').isHidden(), 'no Resume while running');
    assert.ok(await page.locator('#btn-pause').isEnabled(), 'Pause while running');

    // Start during a run asks first; "keep" leaves the run alone.
    await page.click('#btn-start');
    await page.locator('#restart-ask').waitFor({ state: 'visible', timeout: 5000 });
    await page.screenshot({ path: path.join(OUT_DIR, 'operator-restart-ask.png') });
    await page.click('#btn-restart-no');
    assert.ok(await page.locator('#restart-ask').isHidden());
    assert.equal((await logLines(page, /calibration started/)).length, 1, 'the run was not restarted');
    const before = await runMove(page);
    await untilMove(page, before + 1);

    // Pause: Resume appears, Pause goes; Resume continues the same run.
    await page.click('#btn-pause');
    await page.locator('#btn-resume:visible').waitFor({ timeout: 5000 });
    assert.ok(await page.locator('#btn-pause').isHidden(), 'no Pause while paused');
    await page.locator('#run-status', { hasText: /^Paused at move \d+/ }).waitFor({ timeout: 5000 });
    await page.click('#btn-resume');
    await page.locator('#run-status', { hasText: /^Running: move/ }).waitFor({ timeout: 10000 });
    assert.ok(await page.locator('#btn-resume').isHidden());

    // STOP: stopped by the operator, no error, no Resume; Start begins a new run.
    const at = await runMove(page);
    await page.click('#btn-stop');
    await page.locator('#run-status', { hasText: /^Stopped by the operator at move \d+/ }).waitFor({ timeout: 5000 });
    const stoppedAt = await runMove(page);
    assert.ok(stoppedAt >= at, `stopped at ${stoppedAt}, was at ${at}`);
    await page.waitForTimeout(1500);
    assert.ok(await page.locator('#btn-resume').isHidden(), 'no Resume after STOP');
    assert.ok(await page.locator('#btn-pause').isHidden(), 'no Pause after STOP');
    assert.ok(await page.locator('#error').isHidden(), 'a STOP is not an error');
    assert.deepEqual(await logLines(page, /failed|error/i), [], 'nothing logged as a failure');
    assert.equal(await page.locator('#btn-start').textContent(), 'Start');
    assert.match(await page.locator('#run-status').textContent(), /^Stopped by the operator at move \d+/, 'the stop stays a stop');
    await page.screenshot({ path: path.join(OUT_DIR, 'operator-stopped.png') });
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('a run lost with the bridge says so after the reconnect and offers Start, not Resume', { timeout: 180000 }, async () => {
  let bridge = await startBridge(['--test-hooks', '--camera-fps', '5']);
  const browser = await launchBrowser();
  try {
    const { page } = await openOperator(browser, bridge);
    await page.locator('#btn-start:enabled').waitFor({ timeout: 20000 });
    await page.click('#btn-start');
    await untilMove(page, 3);
    const listen = new URL(bridge.url).host;
    bridge.proc.kill('SIGKILL');
    await page.locator('#status', { hasText: 'bridge lost' }).waitFor({ timeout: 10000 });
    await page.locator('#run-status', { hasText: /^Bridge lost at move \d+/ }).waitFor({ timeout: 5000 }).catch(async () => {
      assert.fail(`the page does not say the run was lost: ${await page.locator('body').innerText()}`);
    });
    const lostAt = await runMove(page);
    assert.ok(lostAt >= 3, `lost at move ${lostAt}`);
    assert.ok(await page.locator('#light-bridge.bad').isVisible(), 'the bridge light is red');
    assert.ok(await page.locator('#btn-start').isDisabled(), 'no Start without a bridge');
    bridge = await startBridge(['--test-hooks', '--camera-fps', '5'], listen);
    await page.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await page.locator('#run-status', { hasText: `The run was lost at move ${lostAt}: check the robot, then Start.` }).waitFor({ timeout: 10000 });
    assert.ok(await page.locator('#btn-resume').isHidden(), 'no Resume for a lost run');
    await page.locator('#btn-start:enabled').waitFor({ timeout: 15000 });
    await page.screenshot({ path: path.join(OUT_DIR, 'operator-lost-reconnected.png') });
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('Start is refused with the reason without a controller or a camera image', { timeout: 120000 }, async () => {
  const cases = [
    { args: ['--robot', 'kvp://127.0.0.1:1', '--camera', 'pattern'], light: 'robot', reason: /Controller not answering: check/ , shot: 'operator-no-controller.png' },
    { args: ['--camera', 'none'], light: 'camera', reason: /^No camera image: check the cable and the light$/, shot: 'operator-no-camera.png' },
  ];
  for (const c of cases) {
    const bridge = await startBridge(c.args);
    const browser = await launchBrowser();
    try {
      const { page } = await openOperator(browser, bridge);
      // Give the page the time to learn that the part is missing (the camera has a grace).
      await page.locator(`#light-${c.light}.bad`).waitFor({ timeout: 15000 }).catch(() => {});
      assert.ok(await page.locator('#btn-start').isDisabled(), `${c.args}: Start is disabled`);
      assert.ok(await page.locator(`#light-${c.light}.bad`).isVisible(), `${c.args}: the ${c.light} light is red`);
      const reason = (await page.locator('#start-reason').textContent()).trim();
      assert.match(reason, c.reason, `${c.args}: ${reason}`);
      assert.match(await page.locator(`#light-${c.light} .why`).textContent(), c.reason);
      // A click on the disabled Start starts nothing.
      await page.locator('#btn-start').click({ force: true });
      await page.waitForTimeout(1000);
      assert.deepEqual(await logLines(page, /calibration started/), [], `${c.args}: nothing started`);
      assert.match(await page.locator('#run-status').textContent(), /^Not ready: /);
      await page.screenshot({ path: path.join(OUT_DIR, c.shot) });
    } finally {
      await browser.close();
      await bridge.stop();
    }
  }
});

test('a second operator tab is told who is in control since when, counts the same moves, and takes control once the operator is gone', { timeout: 240000 }, async () => {
  const bridge = await startBridge(['--test-hooks', '--camera-fps', '5']);
  const browser = await launchBrowser();
  try {
    const { page: op } = await openOperator(browser, bridge);
    // The same operator link in a second tab.
    const second = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await second.goto(`${bridge.url}#token=${bridge.token}`);
    await second.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
    await second.locator('#banner', { hasText: /^Another operator is in control since \d\d:\d\d/ }).waitFor({ timeout: 10000 });
    const banner = await second.locator('#banner').textContent();
    assert.doesNotMatch(banner, /Remote support view/);
    const now = new Date();
    const [hh, mm] = /since (\d\d):(\d\d)/.exec(banner).slice(1).map(Number);
    const minutes = (now.getHours() * 60 + now.getMinutes() - (hh * 60 + mm) + 1440) % 1440;
    assert.ok(minutes <= 2, `"since ${hh}:${mm}" is the operator's connection time (now ${now})`);
    for (const id of ['#btn-start', '#btn-manual']) assert.ok(await second.locator(id).isDisabled(), `${id} is disabled`);
    await second.screenshot({ path: path.join(OUT_DIR, 'second-operator.png') });

    await op.locator('#btn-start:enabled').waitFor({ timeout: 20000 });
    await op.fill('#speed', '100');
    await op.click('#btn-start');
    await untilMove(second, 5);
    // One move number: once the operator stops, the operator's page, the second tab's
    // status and its log of the operator's moves all name the same move (the log may
    // end one before when STOP came while the last move was only previewed).
    await op.click('#btn-stop');
    await op.locator('#run-status', { hasText: /^Stopped by the operator at move \d+/ }).waitFor({ timeout: 10000 });
    const opAt = await runMove(op);
    await second.locator('#run-status', { hasText: /^Stopped by the operator at move \d+/ }).waitFor({ timeout: 20000 }).catch(() => {});
    await second.waitForTimeout(1500);
    const started = await logLines(second, /operator's move \d+ started/);
    assert.ok(started.length >= 3, `the second tab logs the operator's moves: ${started}`);
    const logged = Number(/move (\d+)/.exec(started.at(-1))[1]);
    const shown = await runMove(second);
    assert.equal(shown, opAt, `the operator stopped at move ${opAt}, the second tab says ${await second.locator('#run-status').textContent()}`);
    assert.ok(opAt - logged >= 0 && opAt - logged <= 1, `the second tab's log ends at move ${logged}, the operator at ${opAt}`);
    // Its log counts 1, 2, 3...: the same numbers as the operator's progress.
    const numbers = started.map((l) => Number(/move (\d+)/.exec(l)[1]));
    assert.deepEqual(numbers, numbers.map((_, i) => numbers[0] + i), `moves in the second tab's log: ${numbers}`);

    // The operator closes the page: the tab with the operator link may take control.
    await op.close();
    await second.locator('#btn-take-control:visible').waitFor({ timeout: 15000 });
    assert.match(await second.locator('#banner').textContent(), /No operator is in control/);
    await second.click('#btn-take-control');
    await second.locator('#status-detail', { hasText: /· operator ·/ }).waitFor({ timeout: 15000 });
    await second.locator('#banner').waitFor({ state: 'hidden', timeout: 5000 });
    await second.locator('#btn-start:enabled').waitFor({ timeout: 20000 });
    assert.ok(await second.locator('#btn-take-control').isHidden());
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('a second tab with the operator link requests control; the operator keeps it, then hands it over between runs', { timeout: 180000 }, async () => {
  const bridge = await startBridge(['--camera-fps', '5']);
  const browser = await launchBrowser();
  try {
    const { page: op, errors } = await openOperator(browser, bridge);
    const second = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await second.goto(`${bridge.url}#token=${bridge.token}`);
    await second.locator('#banner', { hasText: /^Another operator is in control/ }).waitFor({ timeout: 20000 });
    // A supporter without the operator link cannot ask.
    const remote = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await remote.goto(bridge.url);
    await remote.locator('#banner', { hasText: 'read-only' }).waitFor({ timeout: 20000 });
    assert.ok(await remote.locator('#btn-request-control').isHidden(), 'no request without the operator link');

    // Asked and kept.
    await second.click('#btn-request-control');
    await second.locator('#banner', { hasText: 'waiting for the operator' }).waitFor({ timeout: 10000 });
    await op.locator('#handover-ask:visible', { hasText: /asks for control/ }).waitFor({ timeout: 10000 });
    await op.screenshot({ path: path.join(OUT_DIR, 'handover-ask.png') });
    await op.click('#btn-keep-control');
    await second.locator('#banner', { hasText: 'The operator kept control' }).waitFor({ timeout: 10000 });
    await op.locator('#handover-ask').waitFor({ state: 'hidden', timeout: 5000 });
    assert.match(await op.locator('#status-detail').textContent(), /· operator ·/);

    // During a run, the operator cannot hand over (the run would be lost).
    await op.locator('#btn-start:enabled').waitFor({ timeout: 20000 });
    await op.fill('#speed', '100');
    await op.click('#btn-start');
    await untilMove(op, 2);
    await second.click('#btn-request-control');
    await op.locator('#handover-ask:visible', { hasText: /Finish or stop the run first/ }).waitFor({ timeout: 10000 });
    assert.ok(await op.locator('#btn-hand-over').isDisabled(), 'no hand-over during a run');
    await op.click('#btn-stop');
    await op.locator('#run-status', { hasText: /^Stopped by the operator/ }).waitFor({ timeout: 10000 });

    // Stopped: handed over. The second tab becomes the operator, the first read-only.
    await op.locator('#btn-hand-over:enabled').waitFor({ timeout: 10000 });
    await op.click('#btn-hand-over');
    await second.locator('#status-detail', { hasText: /· operator ·/ }).waitFor({ timeout: 15000 });
    await second.locator('#btn-start:enabled').waitFor({ timeout: 20000 });
    await op.locator('#status-detail', { hasText: /observer/ }).waitFor({ timeout: 15000 });
    await op.locator('#banner', { hasText: /^Another operator is in control/ }).waitFor({ timeout: 10000 });
    assert.ok(await op.locator('#btn-request-control').isVisible(), 'the old operator may ask back');
    assert.ok(await op.locator('#error').isHidden(), `no "bridge lost" after a hand-over: ${await op.locator('#error').textContent()}`);
    await op.screenshot({ path: path.join(OUT_DIR, 'handover-done.png') });
    assert.deepEqual(errors, [], 'no page errors');
  } finally {
    await browser.close();
    await bridge.stop();
  }
});
